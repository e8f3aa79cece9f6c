//! Where the golden files and the real recordings live, and how a test skips without them.

use std::path::PathBuf;

/// `../shared` beside the repository.
pub fn shared_dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared"))
}

/// The golden folder, or `None` (after saying so) when it is absent.
pub fn golden_dir(test: &str) -> Option<PathBuf> {
    let dir = shared_dir().join("golden");
    if dir.join("README.md").exists() {
        Some(dir)
    } else {
        eprintln!("SKIPPED {test}: {} is absent (golden outputs of the reference code)", dir.display());
        None
    }
}

/// The real recordings folder `../shared/data/leigh`, or `None` (after saying so).
pub fn leigh_dir(test: &str) -> Option<PathBuf> {
    let dir = shared_dir().join("data/leigh");
    if dir.join("leigh_pos1.csv").exists() {
        Some(dir)
    } else {
        eprintln!("SKIPPED {test}: {} is absent (real recordings)", dir.display());
        None
    }
}
