//! The shipped consumers — `shared/ipc/examples/consumer.rs` and `examples/python/consumer.py` — receive
//! detections from a launched real-time set on the live simulator.

use crate::common::*;
use crate::pipeline::launch_config;
use drow_ipc::contract::Mode;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

#[allow(dead_code)]
#[path = "../../shared/ipc/examples/consumer.rs"]
mod consumer_example;

/// The project's Python with the iceoryx2 bindings: `.venv` of this checkout, else of /work/main.
fn python() -> Option<PathBuf> {
    let local = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/.venv/bin/python"));
    let main = PathBuf::from("/work/main/.venv/bin/python");
    [local, main].into_iter().find(|p| p.exists()).or_else(|| {
        eprintln!("SKIPPED the Python consumer: no .venv/bin/python (run scripts/setup.sh)");
        None
    })
}

#[test]
fn the_rust_and_python_consumers_receive_detections() {
    if model_path().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let prefix = unique_prefix("consumers");
    let config = launch_config(dir.path(), &prefix, Mode::Realtime, "kind = \"sim\"\nprofile = \"sick-s300\"\nseed = 3", "", 1);
    let mut launcher = Command::new(bin("drow")).args(["launch", "--config", config.to_str().unwrap()]).stderr(Stdio::null()).spawn().unwrap();

    let py = python().map(|py| {
        Command::new(py)
            .args([concat!(env!("CARGO_MANIFEST_DIR"), "/examples/python/consumer.py"), "--prefix", &prefix, "--count", "3", "--timeout", "20"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    });
    let rust = {
        let prefix = prefix.clone();
        std::thread::spawn(move || consumer_example::run(consumer_example::Args { prefix, mode: Mode::Realtime, count: 3, timeout: 20.0 }))
    };
    let rust_result = rust.join().unwrap();
    let py_out = py.map(|mut child| {
        let status = wait_with_timeout(&mut child, Duration::from_secs(25)).expect("the Python consumer finishes");
        let out = std::io::read_to_string(child.stdout.take().unwrap()).unwrap();
        let err = std::io::read_to_string(child.stderr.take().unwrap()).unwrap();
        (status.success(), out, err)
    });
    signal(launcher.id(), libc::SIGTERM);
    wait_with_timeout(&mut launcher, Duration::from_secs(8)).expect("launcher stops");

    rust_result.expect("the Rust consumer received 3 frames");
    if let Some((ok, out, err)) = py_out {
        assert!(ok, "consumer.py failed: {err}");
        let frames: Vec<&str> = out.lines().filter(|l| l.starts_with("frame ") && l.contains(" detections, ")).collect();
        assert_eq!(frames.len(), 3, "{out}");
        assert!(frames.iter().all(|l| l.contains("[laser]")), "the header is read field by field: {out}");
    }
}
