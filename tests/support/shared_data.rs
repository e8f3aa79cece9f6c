//! Where the data outside the repository lives (`../shared`: real recordings and the golden
//! outputs of the reference code), and how a test skips, saying so, where it is absent.
//! Included with `#[path]` by every test crate, and by the library tests and benches that read `../shared`.

use std::path::PathBuf;

/// `../shared` beside the repository, or `$DROW_SHARED` when set.
pub fn shared_dir() -> PathBuf {
    match std::env::var_os("DROW_SHARED") {
        Some(dir) if !dir.is_empty() => PathBuf::from(dir),
        _ => repo_root().join("../shared"),
    }
}

/// The top folder of the workspace (the one with `Cargo.lock`), from whichever crate of it
/// includes this file.
pub fn repo_root() -> PathBuf {
    let here = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    here.ancestors().find(|d| d.join("Cargo.lock").exists()).unwrap_or(here).to_path_buf()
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
