//! Running the built `drow` binary.

use std::process::{Command, Output};

#[path = "../support/shared_data.rs"]
mod shared_data;
pub use shared_data::*;

#[path = "../support/processes.rs"]
mod processes;
pub use processes::bin;

/// Runs `drow ARGS...` and returns its output.
pub fn drow(args: &[&str]) -> Output {
    Command::new(bin("drow")).args(args).output().expect("drow binary runs")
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
