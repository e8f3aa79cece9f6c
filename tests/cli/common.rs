//! Running the built `drow` binary.

use std::path::PathBuf;
use std::process::{Command, Output};

/// `../shared` beside the repository.
pub fn shared_dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared"))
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

/// Runs `drow ARGS...` and returns its output.
pub fn drow(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_drow")).args(args).output().expect("drow binary runs")
}

/// Runs `drow ARGS...`, asserting success; returns stdout.
pub fn drow_ok(args: &[&str]) -> String {
    let out = drow(args);
    assert!(
        out.status.success(),
        "drow {args:?} failed: {}\n{}",
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}
