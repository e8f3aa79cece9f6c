//! Where the data outside the repository lives (`../shared`: real recordings and the golden
//! outputs of the reference code), and how a test skips, saying so, where it is absent.
//! Included by every test crate with `#[path]`.

use std::path::PathBuf;

/// `../shared` beside the repository, or `$DROW_SHARED` when set.
pub fn shared_dir() -> PathBuf {
    match std::env::var_os("DROW_SHARED") {
        Some(dir) if !dir.is_empty() => PathBuf::from(dir),
        _ => PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared")),
    }
}

fn present(test: &str, dir: PathBuf, marker: &str, what: &str) -> Option<PathBuf> {
    if dir.join(marker).exists() {
        Some(dir)
    } else {
        eprintln!("SKIPPED {test}: {} is absent ({what})", dir.display());
        None
    }
}

/// The golden folder, or `None` (after saying so).
#[allow(dead_code)]
pub fn golden_dir(test: &str) -> Option<PathBuf> {
    present(test, shared_dir().join("golden"), "README.md", "golden outputs of the reference code")
}

/// The real recordings `../shared/data/leigh`, or `None` (after saying so).
#[allow(dead_code)]
pub fn leigh_dir(test: &str) -> Option<PathBuf> {
    present(test, shared_dir().join("data/leigh"), "leigh_pos1.csv", "real recordings")
}
