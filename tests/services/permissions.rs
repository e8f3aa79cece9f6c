//! Who may touch a running set (issue 25): iceoryx2 creates the set's nodes, services and
//! shared-memory segments for the user that runs it only, so a process of another user can
//! neither read its scans nor publish into it. Needs root (to run a process as `nobody`) and
//! util-linux's `setpriv`; skips with a message otherwise.

use super::common::*;
use drow_ipc::contract::Mode;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

/// The binary `name` where `nobody` can run it: linked (or copied) into a world-readable folder,
/// since the checkout itself may sit in a folder only its owner enters.
fn reachable(dir: &Path, name: &str) -> PathBuf {
    let to = dir.join(name);
    if std::fs::hard_link(bin(name), &to).is_err() {
        std::fs::copy(bin(name), &to).unwrap();
    }
    to
}

/// `program ARGS...` as uid/gid 65534 without supplementary groups: (success, stderr).
fn as_nobody(program: &Path, args: &[&str]) -> (bool, String) {
    let mut child = Command::new("setpriv")
        .args(["--reuid=65534", "--regid=65534", "--clear-groups"])
        .arg(program)
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let status = wait_with_timeout(&mut child, Duration::from_secs(15)).expect("refused promptly, not hanging");
    (status.success(), std::io::read_to_string(child.stderr.take().unwrap()).unwrap_or_default())
}

#[test]
fn another_user_can_neither_read_the_scans_nor_publish_into_the_set() {
    if unsafe { libc::geteuid() } != 0 || Command::new("setpriv").arg("--version").output().is_err() {
        eprintln!("SKIPPED the shared-memory permission test: it needs root and setpriv to run a process as another user");
        return;
    }
    let prefix = unique_prefix("perm");
    let dir = tempfile::tempdir().unwrap();
    std::fs::set_permissions(dir.path(), std::fs::Permissions::from_mode(0o755)).unwrap();
    let out = dir.path().join("out");
    std::fs::create_dir(&out).unwrap();
    std::fs::set_permissions(&out, std::fs::Permissions::from_mode(0o777)).unwrap();
    let (drow, ingest) = (reachable(dir.path(), "drow"), reachable(dir.path(), "scan-ingest"));

    let mut set = KillOnDrop(spawn_ingest(&["--prefix", &prefix, "--kind", "sim"]));
    let (_node, mut input) = subscribe(&prefix, Mode::Realtime);
    assert!(next_frame(&mut input, Duration::from_secs(10)).is_some(), "the owner's subscriber receives scans");

    let mcap = out.join("theirs.mcap");
    let (ok, err) = as_nobody(&drow, &["record", "--prefix", &prefix, "--out", mcap.to_str().unwrap(), "--duration", "2"]);
    assert!(!ok && err.contains("a set's shared memory is only for the user that runs it") && !err.contains("panicked"), "another user's recorder: {err}");
    assert!(std::fs::metadata(&mcap).map_or(true, |m| m.len() < 1000), "nothing of the scans was written");
    let (ok, err) = as_nobody(&ingest, &["--prefix", &prefix, "--kind", "sim"]);
    assert!(!ok && err.contains("only for the user that runs it") && !err.contains("panicked"), "another user's publisher: {err}");

    // The control: the same binary, as the owner, records the scans.
    let mine = out.join("mine.mcap");
    let status = Command::new(&drow).args(["record", "--prefix", &prefix, "--out", mine.to_str().unwrap(), "--duration", "2"]).output().unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    assert!(String::from_utf8_lossy(&status.stdout).contains(" scans,"), "{}", String::from_utf8_lossy(&status.stdout));
    assert!(next_frame(&mut input, Duration::from_secs(5)).is_some(), "the set kept streaming");
    signal(set.0.id(), libc::SIGTERM);
    assert!(wait_with_timeout(&mut set.0, Duration::from_secs(10)).expect("stops").success());
}
