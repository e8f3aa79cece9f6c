//! Child processes of the tests: waiting with a deadline, signals, liveness, the processes a
//! service set left behind. Included by the test crates that start processes, with `#[path]`.
#![allow(dead_code)]

use std::process::Child;
use std::time::{Duration, Instant};

/// Waits for a child with a timeout; kills it on timeout.
pub fn wait_with_timeout(child: &mut Child, timeout: Duration) -> Option<std::process::ExitStatus> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if let Some(s) = child.try_wait().expect("wait") {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    let _ = child.wait();
    None
}

/// Sends a signal to a process.
pub fn signal(pid: u32, sig: libc::c_int) {
    // SAFETY: kill(2) with a pid the test started.
    unsafe { libc::kill(pid as libc::pid_t, sig) };
}

/// Sends a signal to every process of a group, as a terminal's Ctrl-C does.
pub fn signal_group(pgid: u32, sig: libc::c_int) {
    // SAFETY: kill(2) with the negated id of a process group the test created.
    unsafe { libc::kill(-(pgid as libc::pid_t), sig) };
}

/// True if a process with this pid exists (and is not a zombie of ours).
pub fn alive(pid: u32) -> bool {
    // SAFETY: signal 0 only checks for existence.
    unsafe { libc::kill(pid as libc::pid_t, 0) == 0 }
}

/// Pids of a process's children, over all its threads (the supervisor may spawn from any).
pub fn children_of(pid: u32) -> Vec<u32> {
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else { return Vec::new() };
    tasks
        .filter_map(|t| std::fs::read_to_string(t.ok()?.path().join("children")).ok())
        .flat_map(|list| list.split_whitespace().filter_map(|p| p.parse().ok()).collect::<Vec<u32>>())
        .collect()
}

/// Pids of live processes whose command line contains `needle` (e.g. a service set's prefix).
pub fn processes_with(needle: &str) -> Vec<u32> {
    let Ok(entries) = std::fs::read_dir("/proc") else { return Vec::new() };
    entries
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
        .filter(|pid| {
            let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            String::from_utf8_lossy(&cmdline).replace('\0', " ").contains(needle)
        })
        .collect()
}

/// A binary of the workspace (`drow`, `scan-ingest`, ...) in the target folder this test runs
/// from. Cargo names only its own package's binaries to a test (`CARGO_BIN_EXE_*`), and every
/// service is a crate of its own, so `scripts/test.sh` builds them all first.
pub fn bin(name: &str) -> std::path::PathBuf {
    let exe = std::env::current_exe().expect("the test's own path");
    // target/<profile>/deps/<test> -> target/<profile>/<name>
    let path = exe.parent().and_then(|deps| deps.parent()).expect("a test runs from target/<profile>/deps").join(name);
    assert!(path.exists(), "{} is missing: build the workspace first (cargo build --all-targets)", path.display());
    path
}

/// A child that is killed when the guard goes, so that a failing test leaves no process behind.
pub struct KillOnDrop(pub Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        if matches!(self.0.try_wait(), Ok(None)) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

impl std::ops::Deref for KillOnDrop {
    type Target = Child;
    fn deref(&self) -> &Child {
        &self.0
    }
}

impl std::ops::DerefMut for KillOnDrop {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.0
    }
}
