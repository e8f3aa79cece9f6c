//! ROS 2 over DDS against an independent participant: Eclipse Cyclone DDS from PyPI
//! (`tests/support/ros2_peer.py`, the message layouts declared from their .msg files) publishes
//! `sensor_msgs/LaserScan` and `nav_msgs/Odometry` to `scan-ingest --kind ros2`, and subscribes to
//! the `ros2-bridge`'s `geometry_msgs/PoseArray` and `vision_msgs/Detection3DArray`. Each test
//! runs on a DDS domain of its own, so that parallel tests do not hear each other.

use crate::common::*;
use drow_ipc::contract::Mode;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

const PEER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/support/ros2_peer.py");

/// The venv's Python with `cyclonedds` (scripts/requirements.txt), or `None` after saying so.
pub fn python() -> Option<PathBuf> {
    let with_dds = venv_python().filter(|p| Command::new(p).args(["-c", "import cyclonedds.domain"]).output().is_ok_and(|o| o.status.success()));
    if with_dds.is_none() {
        eprintln!("SKIPPED the ROS 2 tests: no .venv/bin/python with cyclonedds (run scripts/setup.sh)");
    }
    with_dds
}

/// A DDS domain for one test (1..=200), from the process and the tag.
pub fn domain(tag: &str) -> String {
    let h = tag.bytes().fold(std::process::id() as u64, |h, b| h.wrapping_mul(31).wrapping_add(b as u64));
    (1 + h % 200).to_string()
}

/// A ROS 2 topic name from a test prefix (ROS names take letters, digits and underscores).
pub fn ros_topic(prefix: &str, name: &str) -> String {
    format!("/{}_{name}", prefix.replace('-', "_"))
}

pub fn peer(python: &PathBuf, domain: &str, args: &[&str]) -> Child {
    Command::new(python).arg(PEER).args(args).env("ROS_DOMAIN_ID", domain).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()
}

#[test]
fn laser_scans_from_an_independent_dds_participant_are_published_with_their_odometry() {
    let Some(python) = python() else { return };
    let prefix = unique_prefix("ros2-in");
    let domain = domain(&prefix);
    let (scan_topic, odom_topic) = (ros_topic(&prefix, "scan"), ros_topic(&prefix, "odom"));
    let (_node, mut input) = subscribe(&prefix, Mode::Realtime);
    let ingest = Command::new(bin("scan-ingest"))
        .args(["--prefix", &prefix, "--kind", "ros2", "--topic", &scan_topic, "--odom-topic", &odom_topic, "--sensor", "sick-s300"])
        .env("ROS_DOMAIN_ID", &domain)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut ingest = KillOnDrop(ingest);
    let mut sender = peer(&python, &domain, &["scans", "--topic", &scan_topic, "--odom-topic", &odom_topic, "--count", "60", "--rate", "20", "--beams", "60"]);
    let received = collect(&mut input, Duration::from_secs(6), Duration::ZERO);
    let status = wait_with_timeout(&mut sender, Duration::from_secs(10)).expect("the peer finishes");
    assert!(status.success(), "ros2_peer.py: {}", std::io::read_to_string(sender.stderr.take().unwrap()).unwrap_or_default());
    signal(ingest.0.id(), libc::SIGTERM);
    let status = wait_with_timeout(&mut ingest.0, Duration::from_secs(10)).expect("scan-ingest stops on SIGTERM");
    let log = std::io::read_to_string(ingest.0.stderr.take().unwrap()).unwrap_or_default();
    assert!(status.success(), "scan-ingest: {log}");

    // Discovery takes a moment, so the first scans may be missed; what arrives is exact.
    assert!(received.frames.len() >= 30, "{} of 60 scans arrived: {log}", received.frames.len());
    let mut last = None;
    for (h, ranges) in &received.frames {
        let i = ((h.stamp_ns - 100_000_000_000) as f64 / 50e6).round() as usize;
        assert_eq!(h.stamp_ns, 100_000_000_000 + i as u64 * 50_000_000, "the sensor stamp to the nanosecond");
        assert!(last < Some(i) || last.is_none(), "in order");
        last = Some(i);
        assert_eq!((h.sensor.n_beams, ranges.len()), (60, 60));
        for (b, r) in ranges.iter().enumerate() {
            assert_eq!(*r, (1.0 + i as f64 / 100.0 + b as f64 / 1000.0) as f32, "scan {i} beam {b}: as sent (f64 rounded to f32)");
        }
        assert!((h.sensor.fov_rad - 4.0).abs() < 1e-5);
        let odom = h.odom.pose().expect("odometry at the scan");
        assert!((odom.translation.x - 0.1 * i as f64).abs() < 1e-9 && (h.odom.phi - 0.01 * i as f64).abs() < 1e-9, "scan {i}: {:?}", h.odom);
    }
}
