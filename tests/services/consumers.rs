//! The shipped consumers — `shared/ipc/examples/consumer.rs` and `examples/python/consumer.py` — receive
//! tracks and detections from a launched real-time set on the live simulator.

use crate::common::*;
use crate::pipeline::launch_config;
use drow_ipc::contract::Mode;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

#[allow(dead_code)]
#[path = "../../shared/ipc/examples/consumer.rs"]
mod consumer_example;

/// The project's Python with the iceoryx2 bindings: `.venv` of this checkout, else of /work/main.
fn python() -> Option<PathBuf> {
    let main = PathBuf::from("/work/main/.venv/bin/python");
    venv_python().or_else(|| main.exists().then_some(main)).or_else(|| {
        eprintln!("SKIPPED the Python consumer: no .venv/bin/python (run scripts/setup.sh)");
        None
    })
}

/// A real-time set on the live simulated S300 under a prefix of its own: the prefix and `drow launch`.
fn launch_live_simulator(dir: &Path, tag: &str) -> (String, Child) {
    let prefix = unique_prefix(tag);
    let config = launch_config(dir, &prefix, Mode::Realtime, "kind = \"sim\"\nprofile = \"sick-s300\"\nseed = 3", "", 1);
    let launcher = Command::new(bin("drow")).args(["launch", "--config", config.to_str().unwrap()]).stderr(Stdio::null()).spawn().unwrap();
    (prefix, launcher)
}

fn stop(launcher: &mut Child) {
    signal(launcher.id(), libc::SIGTERM);
    wait_with_timeout(launcher, Duration::from_secs(8)).expect("launcher stops");
}

#[test]
fn the_rust_and_python_consumers_receive_tracks_and_detections() {
    if model_path().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (prefix, mut launcher) = launch_live_simulator(dir.path(), "consumers");

    let python = python();
    let py: Vec<_> = ["tracks", "detections"]
        .into_iter()
        .filter_map(|topic| {
            let child = Command::new(python.as_ref()?)
                .args([concat!(env!("CARGO_MANIFEST_DIR"), "/examples/python/consumer.py"), "--prefix", &prefix, "--topic", topic, "--all"])
                .args(["--count", "3", "--timeout", "20"])
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
            Some((topic, child))
        })
        .collect();
    let rust: Vec<_> = ["tracks", "detections"]
        .into_iter()
        .map(|topic| {
            let args = consumer_example::Args { prefix: prefix.clone(), mode: Mode::Realtime, count: 3, timeout: 20.0, topic: topic.into(), all: false };
            (topic, std::thread::spawn(move || consumer_example::run(args)))
        })
        .collect();
    let rust_results: Vec<_> = rust.into_iter().map(|(topic, t)| (topic, t.join().unwrap())).collect();
    let py_out: Vec<_> = py
        .into_iter()
        .map(|(topic, mut child)| {
            let status = wait_with_timeout(&mut child, Duration::from_secs(25)).expect("the Python consumer finishes");
            let out = std::io::read_to_string(child.stdout.take().unwrap()).unwrap();
            let err = std::io::read_to_string(child.stderr.take().unwrap()).unwrap();
            (topic, status.success(), out, err)
        })
        .collect();
    stop(&mut launcher);

    for (topic, result) in rust_results {
        result.unwrap_or_else(|e| panic!("the Rust consumer of {topic} did not receive 3 frames: {e}"));
    }
    for (topic, ok, out, err) in py_out {
        assert!(ok, "consumer.py --topic {topic} failed: {err}");
        let lines: Vec<&str> = match topic {
            "tracks" => out.lines().filter(|l| l.starts_with("update ") && l.contains(" tracks, ")).collect(),
            _ => out.lines().filter(|l| l.starts_with("frame ") && l.contains(" detections, ")).collect(),
        };
        assert_eq!(lines.len(), 3, "{topic}: {out}");
        assert!(lines.iter().all(|l| l.contains("[laser]")), "the header is read field by field: {out}");
        if topic == "tracks" {
            // --all prints every track; the simulated aisle has people from the first frames.
            assert!(lines.iter().any(|l| l.contains(" odom (")), "tracks are read record by record: {out}");
        }
    }
}

/// `drow profile` beside a running set, every topic and `--light` (the outputs only): both give
/// every stage and hop, from the headers' stamps; only the full one has the upstream topics' rates.
#[test]
fn drow_profile_reads_every_stage_from_every_topic_or_from_the_outputs_only() {
    if model_path().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (prefix, mut launcher) = launch_live_simulator(dir.path(), "profile");
    // Side by side, so that the test stays short.
    let profile = |light: bool| {
        let mut cmd = Command::new(bin("drow"));
        cmd.args(["profile", "--prefix", &prefix, "--duration", "4"]).stdout(Stdio::piped()).stderr(Stdio::piped());
        if light {
            cmd.arg("--light");
        }
        cmd.spawn().unwrap()
    };
    let (full, light) = (profile(false), profile(true));
    let (full, light) = (full.wait_with_output().unwrap(), light.wait_with_output().unwrap());
    stop(&mut launcher);

    for (what, out) in [("drow profile", &full), ("drow profile --light", &light)] {
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{what}: {}{text}", String::from_utf8_lossy(&out.stderr));
        // A latency row is its name, then frames, p50, p90, p99 and max.
        let frames_of = |row: &str| {
            text.lines().find_map(|l| {
                let fields: Vec<&str> = l.split_whitespace().collect();
                let name = fields.len().checked_sub(5).map(|n| fields[..n].join(" "))?;
                (name == row).then(|| fields[fields.len() - 5].parse::<usize>().ok()).flatten()
            })
        };
        for row in ["scan-ingest", "hop scans -> cutout-builder", "cutout-builder", "hop cutouts -> inference-worker", "inference-worker", "hop predictions -> voting-publisher", "voting-publisher", "end to end (scan read -> detections out)"] {
            let frames = frames_of(row).unwrap_or_else(|| panic!("{what}: no row {row:?}:\n{text}"));
            assert!(frames >= 5, "{what}: {row} over {frames} frames in 4 s of a 12.5 Hz scanner:\n{text}");
        }
        let has_topic = |topic: &str| text.lines().any(|l| l.starts_with(topic));
        assert!(has_topic("detections (by voting-publisher)"), "{what}:\n{text}");
        assert_eq!(has_topic("cutouts (by cutout-builder)"), what == "drow profile", "{what}: upstream rates only when watched:\n{text}");
    }
}
