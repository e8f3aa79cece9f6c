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

/// The peer's stdout, read as it comes (a full pipe would stop a listener that prints a lot).
pub fn read_out(child: &mut Child) -> std::thread::JoinHandle<String> {
    let out = child.stdout.take().unwrap();
    std::thread::spawn(move || std::io::read_to_string(out).unwrap_or_default())
}

#[test]
fn laser_scans_from_an_independent_dds_participant_are_published_with_their_odometry() {
    let Some(python) = python() else { return };
    let prefix = unique_prefix("ros2-in");
    let odom_topic = ros_topic(&prefix, "odom");
    scans_arrive_with_their_odometry(&python, &prefix, &["--odom-topic", &odom_topic], &["--odom-topic", &odom_topic]);
}

#[test]
fn odometry_from_tf_is_the_odom_to_base_link_transform() {
    let Some(python) = python() else { return };
    let prefix = unique_prefix("ros2-tf");
    scans_arrive_with_their_odometry(&python, &prefix, &["--odom-frames", "odom,base_link"], &["--tf"]);
}

/// The peer's 60 scans, with odometry sent as `peer_odom` says and read as `ingest_odom` says,
/// arrive exact: every range, the stamp to the nanosecond, the pose at the scan.
fn scans_arrive_with_their_odometry(python: &PathBuf, prefix: &str, ingest_odom: &[&str], peer_odom: &[&str]) {
    let domain = domain(prefix);
    let scan_topic = ros_topic(prefix, "scan");
    let (_node, mut input) = subscribe(prefix, Mode::Realtime);
    let ingest = Command::new(bin("scan-ingest"))
        .args(["--prefix", prefix, "--kind", "ros2", "--topic", &scan_topic, "--sensor", "sick-s300"])
        .args(ingest_odom)
        .env("ROS_DOMAIN_ID", &domain)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut ingest = KillOnDrop(ingest);
    let mut args = vec!["scans", "--topic", &scan_topic, "--count", "60", "--rate", "20", "--beams", "60"];
    args.extend(peer_odom);
    let mut sender = peer(python, &domain, &args);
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

#[test]
fn the_bridge_publishes_detections_and_tracks_that_an_independent_participant_reads() {
    let Some(python) = python() else { return };
    bridge_round_trip(&python, "ros2-out", "iron");
}

#[test]
fn humble_reads_the_bridges_markers_in_its_own_layout() {
    let Some(python) = python() else { return };
    bridge_round_trip(&python, "ros2-humble", "humble");
}

/// The bridge's messages as an independent participant reads them, its markers in `layout`.
fn bridge_round_trip(python: &PathBuf, tag: &str, layout: &str) {
    use drow_core::geometry::ros_to_drow;
    use drow_ipc::contract::{monotonic_ns, DetectionRecord, Detections, FrameHeader, Odometry, SensorGeometry, Stage, TensorShape, TrackedObject, Tracks, TRACK_CONFIRMED};
    use drow_ipc::transport::{StageNode, TransportOptions};
    let prefix = unique_prefix(tag);
    let domain = domain(&prefix);
    let topics: Vec<String> = ["dets", "det_array", "tracks", "track_array", "det_markers", "track_markers"].iter().map(|n| ros_topic(&prefix, n)).collect();
    let mut bridge = Command::new(bin("ros2-bridge"))
        .args(["--prefix", &prefix, "--detections-topic", &topics[0], "--detection-array-topic", &topics[1], "--tracks-topic", &topics[2], "--track-array-topic", &topics[3]])
        .args(["--detection-markers-topic", &topics[4], "--track-markers-topic", &topics[5], "--marker-layout", layout])
        .env("ROS_DOMAIN_ID", &domain)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let lines = stderr_lines(&mut bridge);
    let mut args = vec!["listen", "--seconds", "6", "--pose-array", &topics[0], "--detections", &topics[1], "--pose-array", &topics[2], "--detections", &topics[3]];
    args.extend(["--markers", &topics[4], "--markers", &topics[5]]);
    if layout == "humble" {
        args.push("--humble-markers");
    }
    let mut listener = peer(python, &domain, &args);
    let listened = read_out(&mut listener);

    // The set's side: a voting publisher's detections and a tracker's tracks, 40 frames at 20 Hz.
    let det_node = StageNode::new(Stage::VotingPublisher, &prefix, TransportOptions::default()).unwrap();
    let track_node = StageNode::new(Stage::Tracker, &prefix, TransportOptions::default()).unwrap();
    let mut det_out = det_node.output::<Detections>(8).unwrap();
    let mut track_out = track_node.output::<Tracks>(8).unwrap();
    let (x, y) = ros_to_drow(2.0, 0.5);
    let shown = DetectionRecord { flags: drow_ipc::contract::DETECTION_ABOVE_THRESHOLD, ..DetectionRecord::new(x, y, [0.1, 0.05, 0.15, 0.7], 9) };
    let hidden = DetectionRecord::new(-1.0, 3.0, [0.8, 0.05, 0.05, 0.1], 2);
    let track = TrackedObject { id: 42, state: TRACK_CONFIRMED, class: 3, x_odom: 5.0, y_odom: -1.0, vx_odom: 0.0, vy_odom: 1.0, probs: [0.1, 0.0, 0.1, 0.8], ..Default::default() };
    let tentative = TrackedObject { id: 43, x_odom: 1.0, ..Default::default() };
    std::thread::sleep(Duration::from_millis(1500)); // DDS discovery
    for frame in 0..40u64 {
        let mut h = FrameHeader::new(1, frame, frame, 200_000_000_000 + frame * 50_000_000, SensorGeometry::centred(360, 3.2, 20.0, 20.0));
        h.frame_id = drow_ipc::contract::FrameId::new("front_laser").unwrap();
        h.odom = Odometry::new(0.0, 0.0, 0.0);
        h.stages[0].received_ns = monotonic_ns();
        h.shape = TensorShape::detections(2);
        det_out.publish_slice(&h, &[shown, hidden]).unwrap();
        h.shape = TensorShape::detections(2);
        track_out.publish_slice(&h, &[track, tentative]).unwrap();
        std::thread::sleep(Duration::from_millis(50));
    }
    let status = wait_with_timeout(&mut listener, Duration::from_secs(15)).expect("the listener ends");
    let out = listened.join().unwrap();
    assert!(status.success(), "ros2_peer.py listen: {}", std::io::read_to_string(listener.stderr.take().unwrap()).unwrap_or_default());
    signal(bridge.id(), libc::SIGTERM);
    assert!(wait_with_timeout(&mut bridge, Duration::from_secs(10)).expect("the bridge stops on SIGTERM").success());
    assert!(wait_for_line(&lines, "ros2-bridge: published", Duration::from_secs(2)).is_some());

    let messages: Vec<serde_json::Value> = out.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let of = |topic: &str| messages.iter().filter(|m| m["topic"] == topic).collect::<Vec<_>>();
    for topic in &topics {
        assert!(of(topic).len() >= 20, "{topic}: {} of 40 messages", of(topic).len());
    }
    // Detections: only the one above the model's threshold, in the scan's frame, at its ROS position.
    let d = of(&topics[0])[0];
    assert_eq!(d["frame"], "front_laser");
    let stamp = d["stamp_ns"].as_u64().unwrap();
    assert!(stamp >= 200_000_000_000 && (stamp - 200_000_000_000) % 50_000_000 == 0, "the scan's stamp: {stamp}");
    assert_eq!(d["poses"].as_array().unwrap().len(), 1, "{d}");
    assert!((d["poses"][0]["x"].as_f64().unwrap() - 2.0).abs() < 1e-6 && (d["poses"][0]["y"].as_f64().unwrap() - 0.5).abs() < 1e-6, "{d}");
    let a = &of(&topics[1])[0]["detections"][0];
    assert!((a["scores"]["person"].as_f64().unwrap() - 0.7).abs() < 1e-6 && (a["scores"]["walker"].as_f64().unwrap() - 0.15).abs() < 1e-6, "{a}");
    // Tracks: the confirmed one, in the odometry frame, heading along its velocity, its id kept.
    let t = of(&topics[2])[0];
    assert_eq!((t["frame"].as_str(), t["poses"].as_array().map(Vec::len)), (Some("odom"), Some(1)), "{t}");
    assert!((t["poses"][0]["x"].as_f64().unwrap() - 5.0).abs() < 1e-9 && (t["poses"][0]["yaw"].as_f64().unwrap() - std::f64::consts::FRAC_PI_2).abs() < 1e-6, "{t}");
    let ta = &of(&topics[3])[0]["detections"][0];
    assert_eq!(ta["id"], "42");
    assert!((ta["scores"]["person"].as_f64().unwrap() - 0.8).abs() < 1e-6, "{ta}");
    // Markers: each frame clears the last, then a cylinder and a label per object (and an arrow
    // for a moving track), in their frames.
    let dm = &of(&topics[4])[0]["markers"];
    let kinds: Vec<(i64, i64)> = dm.as_array().unwrap().iter().map(|m| (m["type"].as_i64().unwrap(), m["action"].as_i64().unwrap())).collect();
    assert_eq!(kinds, [(0, 3), (3, 0), (9, 0)], "DELETEALL, cylinder, text: {dm}");
    assert_eq!((dm[1]["frame"].as_str(), dm[2]["text"].as_str()), (Some("front_laser"), Some("person 0.70")), "{dm}");
    assert!((dm[1]["position"]["x"].as_f64().unwrap() - 2.0).abs() < 1e-6);
    let tm = &of(&topics[5])[0]["markers"];
    assert_eq!(tm.as_array().unwrap().len(), 4, "DELETEALL, cylinder, text, arrow: {tm}");
    assert_eq!((tm[2]["text"].as_str(), tm[3]["type"].as_i64(), tm[1]["frame"].as_str()), (Some("#42 person 1.0 m/s"), Some(0), Some("odom")), "{tm}");
}

#[test]
fn the_shipped_ros2_set_turns_a_participants_scans_into_detections_it_reads_back() {
    let Some(python) = python() else { return };
    if model_path().is_none() {
        return;
    }
    let domain = domain("ros2-round-trip");
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/config/launch/ros2.toml");
    // The shipped config as it is (prefix ros2, /scan, /odom, the bridge's /drow/* topics), on a
    // domain of its own.
    let set = Command::new(bin("drow")).args(["launch", "--config", config]).env("ROS_DOMAIN_ID", &domain).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let mut set = KillOnDrop(set);
    let mut listener = peer(&python, &domain, &["listen", "--seconds", "12", "--pose-array", "/drow/detections", "--detections", "/drow/detection_array"]);
    let listened = read_out(&mut listener);
    std::thread::sleep(Duration::from_secs(2)); // the set starts and discovers
    let mut sender = peer(&python, &domain, &["scans", "--topic", "/scan", "--odom-topic", "/odom", "--count", "100", "--rate", "12.5", "--beams", "450"]);
    assert!(wait_with_timeout(&mut sender, Duration::from_secs(20)).expect("the peer finishes").success());
    let status = wait_with_timeout(&mut listener, Duration::from_secs(20)).expect("the listener ends");
    let out = listened.join().unwrap();
    assert!(status.success());
    signal(set.0.id(), libc::SIGTERM);
    assert!(wait_with_timeout(&mut set.0, Duration::from_secs(15)).expect("the set stops on SIGTERM").success());

    // One detections message per scan the set kept up with (a real-time set drops what it cannot
    // keep up with), each at the stamp of a scan the peer sent, in the scan's frame.
    let messages: Vec<serde_json::Value> = out.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let poses: Vec<&serde_json::Value> = messages.iter().filter(|m| m["topic"] == "/drow/detections").collect();
    assert!(poses.len() >= 10, "{} detection frames for 100 scans", poses.len());
    for m in &poses {
        let stamp = m["stamp_ns"].as_u64().unwrap();
        assert!(stamp >= 100_000_000_000 && (stamp - 100_000_000_000) % 80_000_000 == 0, "a sent scan's stamp: {stamp}");
        assert_eq!(m["frame"], "laser");
    }
    assert!(messages.iter().any(|m| m["topic"] == "/drow/detection_array"));
}
