//! `scan-ingest --kind bag` on ROS 2 bags that an independent writer makes in the test (the
//! `rosbags` Python package, `tests/support/write_rosbag2.py`), in both storages rosbag2 has
//! (MCAP, sqlite3): every range, stamp and odometry pose published equals what was written; a
//! damaged MCAP file replays what came before the damage and says where; a missing topic and a
//! file that is no bag are one clear error.

use crate::common::*;
use drow_ipc::contract::Mode;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

const WRITER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/support/write_rosbag2.py");

/// The venv's Python, which has `rosbags` (scripts/requirements.txt).
fn python() -> Option<PathBuf> {
    let with_rosbags = venv_python().filter(|p| Command::new(p).args(["-c", "import rosbags"]).output().is_ok_and(|o| o.status.success()));
    if with_rosbags.is_none() {
        eprintln!("SKIPPED the rosbag2 tests: no .venv/bin/python with rosbags (run scripts/setup.sh)");
    }
    with_rosbags
}

fn write_bag(python: &Path, dir: &Path, storage: &str) -> (PathBuf, serde_json::Value) {
    let (bag, expected) = (dir.join(format!("{storage}_bag")), dir.join(format!("{storage}.json")));
    let out = Command::new(python)
        .args([WRITER, "--out", bag.to_str().unwrap(), "--storage", storage, "--expected", expected.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "rosbags writer: {}", String::from_utf8_lossy(&out.stderr));
    (bag, serde_json::from_str(&std::fs::read_to_string(expected).unwrap()).unwrap())
}

fn lossless_args<'a>(prefix: &'a str, path: &'a str) -> Vec<&'a str> {
    vec!["--prefix", prefix, "--mode", "lossless", "--fast", "--kind", "bag", "--path", path, "--topic", "/scan"]
}

#[test]
fn ros2_bags_in_mcap_and_sqlite3_replay_exactly_what_was_written() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    for storage in ["mcap", "sqlite3"] {
        let (bag, expected) = write_bag(&python, dir.path(), storage);
        let prefix = unique_prefix(&format!("rosbag2-{storage}"));
        let (_node, mut input) = subscribe(&prefix, Mode::Lossless);
        let r = replay(&mut input, &lossless_args(&prefix, bag.to_str().unwrap()), Duration::ZERO);
        assert!(r.ok, "{storage}: {}", r.stderr);
        assert!(r.stderr.contains("odometry from /odom"), "{}", r.stderr);
        let scans = expected["scans"].as_array().unwrap();
        assert_eq!(r.received.frames.len(), scans.len(), "{storage}: every scan");
        assert!(r.received.end.is_some(), "end of stream");
        for ((h, ranges), want) in r.received.frames.iter().zip(scans) {
            assert_eq!(h.stamp_ns, want["stamp_ns"].as_u64().unwrap(), "{storage}: stamp");
            let g = h.sensor;
            assert_eq!(g.n_beams as usize, ranges.len());
            assert!((g.angle_min - expected["angle_min"].as_f64().unwrap()).abs() < 1e-6);
            assert!((g.angle_increment - expected["angle_increment"].as_f64().unwrap()).abs() < 1e-6);
            assert!((g.rate_hz - 10.0).abs() < 1e-4);
            for (got, w) in ranges.iter().zip(want["ranges"].as_array().unwrap()) {
                // NaN and inf become DROW's no-return.
                let w = w.as_f64().map_or(29.96, |v| v as f32);
                assert_eq!(*got, w, "{storage}: range");
            }
            let pose: Vec<f64> = want["pose"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            let o = h.odom;
            assert!(o.valid == 1 && (o.x - pose[0]).abs() < 1e-9 && (o.y - pose[1]).abs() < 1e-9 && (o.phi - pose[2]).abs() < 1e-9, "{storage}: odometry {o:?} vs {pose:?}");
        }
        // `drow detect` reads the same bag as a sequence, every scan with its odometry.
        let Some(model) = model_path() else { continue };
        let out = dir.path().join(format!("{storage}.jsonl"));
        let run = Command::new(bin("drow"))
            .args(["detect", "--model", model.to_str().unwrap(), "--data", bag.to_str().unwrap(), "--topic", "/scan", "--out", out.to_str().unwrap(), "--threads", "1"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&run.stderr);
        assert!(run.status.success(), "drow detect on a rosbag2: {err}");
        assert!(err.contains(&format!("{} scans of", scans.len())) && err.contains("with odometry"), "{err}");
        assert!(err.contains(&format!("on {} frames", scans.len())), "every frame of a recording: {err}");
    }
}

#[test]
fn a_damaged_or_wrong_ros2_bag_is_a_clear_error_or_replays_what_came_before() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let (bag, _) = write_bag(&python, dir.path(), "mcap");
    let mcap = std::fs::read_dir(&bag).unwrap().map(|e| e.unwrap().path()).find(|p| p.extension().is_some_and(|e| e == "mcap")).unwrap();

    let prefix = unique_prefix("rosbag2-topic");
    let (ok, _, err) = run_ingest(&["--prefix", &prefix, "--kind", "bag", "--path", bag.to_str().unwrap(), "--topic", "/front_scan"]);
    assert!(!ok && err.contains("no topic /front_scan") && err.contains("/scan (sensor_msgs/msg/LaserScan)"), "{err}");

    // Cut the file at 60%: the scans before the cut replay, the log names the file.
    let bytes = std::fs::read(&mcap).unwrap();
    let cut_dir = dir.path().join("cut");
    std::fs::create_dir(&cut_dir).unwrap();
    let cut = cut_dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let prefix = unique_prefix("rosbag2-cut");
    let (_node, mut input) = subscribe(&prefix, Mode::Lossless);
    let r = replay(&mut input, &lossless_args(&prefix, cut.to_str().unwrap()), Duration::ZERO);
    assert!(r.ok, "{}", r.stderr);
    let n = r.received.frames.len();
    assert!(n > 0 && n < 20, "a prefix of the 20 scans: {n}");
    assert!(r.stderr.contains("damaged") && r.stderr.contains("cut.mcap"), "{}", r.stderr);

    // Not a bag at all: a .db3 and an .mcap that are text.
    for name in ["junk.db3", "junk.mcap"] {
        let junk = dir.path().join(name);
        std::fs::write(&junk, "this is not a bag\n".repeat(100)).unwrap();
        let (ok, _, err) = run_ingest(&["--prefix", &unique_prefix("rosbag2-junk"), "--kind", "bag", "--path", junk.to_str().unwrap(), "--topic", "/scan"]);
        assert!(!ok && err.contains(name), "{name}: {err}");
    }
}
