//! A one-shot `drow` command whose reader went away (`drow sensors | head -1`) ends as `cat`
//! does: killed by SIGPIPE, silently, not with a panic trace on stderr.

use crate::common::bin;
use std::os::unix::process::ExitStatusExt;
use std::process::Command;

#[test]
fn a_command_writing_to_a_closed_pipe_ends_by_sigpipe_without_a_panic() {
    // The read end is closed before the command starts, so its first write fails for sure.
    let (reader, writer) = std::io::pipe().expect("pipe");
    drop(reader);
    let out = Command::new(bin("drow")).arg("sensors").stdout(writer).output().expect("drow runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "drow sensors panicked on a closed stdout:\n{stderr}");
    assert_eq!(out.status.signal(), Some(libc::SIGPIPE), "ended by SIGPIPE, as cat does: {:?}\n{stderr}", out.status);
}
