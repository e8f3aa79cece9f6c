//! The tracker service on its own, its inputs published by this test over iceoryx2 as two
//! voting publishers would: two scanners (front and rear) fused into one track as a person walks
//! from one's field of view into the other's; a NaN detection warned about and skipped; a
//! scanner that goes silent named in a warning while the other one goes on.

use crate::common::*;
use drow_core::geometry::ros_to_drow;
use drow_ipc::contract::{monotonic_ns, DetectionRecord, Detections, FrameHeader, SensorGeometry, Stage, TensorShape, TrackedObject, Tracks};
use drow_ipc::transport::{Next, Output, StageNode, TransportOptions};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Publishes one detections frame of a scanner, as the voting publisher would.
fn publish(out: &mut Output<Detections>, stream: u64, frame: u64, stamp_s: f64, dets: &[DetectionRecord]) {
    let mut h = FrameHeader::new(stream, frame, frame, (stamp_s * 1e9) as u64, SensorGeometry::centred(360, 3.2, 10.0, 20.0));
    h.shape = TensorShape::detections(dets.len());
    for stage in &mut h.stages[..Stage::Tracker as usize] {
        stage.received_ns = monotonic_ns();
        stage.published_ns = stage.received_ns;
    }
    out.publish_slice(&h, dets).unwrap();
}

/// A person detection at a point of the scanner's frame (ROS convention).
fn person_at(x_ros: f64, y_ros: f64) -> DetectionRecord {
    let (x, y) = ros_to_drow(x_ros, y_ros);
    DetectionRecord::new(x, y, [0.1, 0.0, 0.0, 0.9], 12)
}

#[test]
fn two_scanners_fuse_into_one_track_and_a_silent_scanner_is_named() {
    let (front, rear, robot) = (unique_prefix("front"), unique_prefix("rear"), unique_prefix("robot"));
    let front_node = StageNode::new(Stage::VotingPublisher, &front, TransportOptions::default()).unwrap();
    let rear_node = StageNode::new(Stage::VotingPublisher, &rear, TransportOptions::default()).unwrap();
    let mut front_out = front_node.output::<Detections>(8).unwrap();
    let mut rear_out = rear_node.output::<Detections>(8).unwrap();
    let consumer = StageNode::new(Stage::External, &robot, TransportOptions::default()).unwrap();
    let mut tracks = consumer.input::<Tracks>().unwrap();
    let mut child = Command::new(bin("tracker"))
        .args(["--prefix", &robot, "--scanner", &format!("{front}@0.3,0,0"), "--scanner", &format!("{rear}@-0.3,0,3.14159265")])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let lines = stderr_lines(&mut child);
    for out in [&front_out, &rear_out] {
        assert!(out.wait_for_subscribers(1, Duration::from_secs(15)).unwrap(), "the tracker subscribed");
    }
    std::thread::sleep(Duration::from_millis(300));

    // A person walks past the robot's left side, from 3 m ahead to 3 m behind at 1.5 m/s: the
    // front scanner (0.3 m ahead) sees it first, the rear one (0.3 m behind, facing back) after.
    let mut updates: Vec<Vec<TrackedObject>> = Vec::new();
    let frames = 40u64;
    for k in 0..frames {
        let t = k as f64 * 0.1;
        let x = 3.0 - 1.5 * t;
        let front_dets: Vec<DetectionRecord> = if x > 0.4 { vec![person_at(x - 0.3, 1.0)] } else { vec![] };
        let mut rear_dets: Vec<DetectionRecord> = if x < -0.4 { vec![person_at(-(x + 0.3), -1.0)] } else { vec![] };
        if k == 5 {
            rear_dets.push(DetectionRecord { x: f32::NAN, y_ros: f32::NAN, ..person_at(1.0, 1.0) });
        }
        publish(&mut front_out, 1, k, t, &front_dets);
        std::thread::sleep(Duration::from_millis(5));
        publish(&mut rear_out, 2, k, t + 0.004, &rear_dets);
        let deadline = Instant::now() + Duration::from_millis(40);
        while Instant::now() < deadline {
            if let Next::Frame(f) = tracks.next(Duration::from_millis(10)).unwrap() {
                updates.push(f.payload().to_vec());
            }
        }
    }
    assert!(updates.len() as u64 >= frames, "about one update per detections frame: {}", updates.len());
    let confirmed: std::collections::BTreeSet<u64> = updates.iter().flatten().filter(|t| t.is_confirmed()).map(|t| t.id).collect();
    assert_eq!(confirmed.len(), 1, "one person, one identity across both scanners: {confirmed:?}");
    let last = updates.iter().rev().find_map(|u| u.iter().find(|t| t.is_confirmed())).unwrap();
    assert!((last.x_odom + 2.85).abs() < 0.2 && (last.y_odom - 1.0).abs() < 0.1, "odometry frame (= robot frame here): {last:?}");
    assert!((last.vx_odom + 1.5).abs() < 0.2 && last.vy_odom.abs() < 0.2, "velocity: {last:?}");
    assert!(
        wait_for_line(&lines, "skipped 1 detection", Duration::from_secs(2)).is_some_and(|l| l.contains("non-finite")),
        "the NaN detection is warned about"
    );

    // The rear scanner goes silent; the front one keeps publishing (nothing seen).
    for k in frames..frames + 30 {
        publish(&mut front_out, 1, k, k as f64 * 0.1, &[]);
        std::thread::sleep(Duration::from_millis(100));
    }
    let silent = wait_for_line(&lines, "no detections for", Duration::from_secs(2)).expect("the silent scanner is named");
    assert!(silent.contains(&format!("drow/{rear}/detections")), "{silent}");
    signal(child.id(), libc::SIGTERM);
    assert!(wait_with_timeout(&mut child, Duration::from_secs(5)).expect("stops on SIGTERM").success());
    let out = std::io::read_to_string(child.stdout.take().unwrap()).unwrap();
    assert!(out.starts_with("tracker: received ") && out.contains("rejected 0"), "{out}");
}

#[test]
fn a_bad_scanner_argument_or_tracker_file_is_one_clear_error() {
    for (args, needle) in [
        (vec!["--scanner", "front@1,2"], "X,Y,YAW"),
        (vec!["--scanner", "a", "--scanner", "a"], "named twice"),
        (vec!["--tracker", "/nonexistent/tracker.toml"], "/nonexistent/tracker.toml"),
    ] {
        let out = Command::new(bin("tracker")).args(["--prefix", &unique_prefix("badargs")]).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(needle) && !err.contains("panicked"), "{args:?}: {err}");
    }
}
