//! scan-ingest replaying a real recording in lossless mode delivers every scan, in order, exactly.

use crate::common::*;
use drow_core::dataset::Sequence;
use drow_ipc::contract::{Mode, CONTRACT_VERSION};
use std::time::Duration;

#[test]
fn lossless_replay_of_leigh_pos1_delivers_every_scan_exactly_in_order() {
    let Some(dir) = leigh_dir("lossless_replay_of_leigh_pos1_delivers_every_scan_exactly_in_order") else { return };
    let prefix_path = dir.join("leigh_pos1");
    let expected = Sequence::load(&prefix_path, None).unwrap();
    let prefix = unique_prefix("replay");
    let (_node, mut input) = subscribe(&prefix, Mode::Lossless);
    // A consumer slower than the source: back-pressure must hold the source, not drop frames.
    let run = replay(
        &mut input,
        &["--prefix", &prefix, "--mode", "lossless", "--fast", "--path", prefix_path.to_str().unwrap()],
        Duration::from_micros(500),
    );
    assert!(run.ok, "scan-ingest failed: {}", run.stderr);
    assert!(run.stdout.contains("sent 400 frames") && run.stdout.contains("dropped 0"), "{}", run.stdout);
    let mut got = run.received;

    let end = got.end.take().expect("end-of-stream received");
    assert_eq!(end.frame, 400, "end-of-stream carries the frame count");
    assert_eq!(got.frames.len(), expected.scans.len(), "every scan arrives");
    assert_eq!(input.stats().dropped, 0);
    let stream = got.frames[0].0.stream_id;
    for (k, ((h, ranges), scan)) in got.frames.iter().zip(&expected.scans).enumerate() {
        assert_eq!(h.frame, k as u64, "in order");
        assert_eq!(h.seq, scan.seq);
        assert_eq!(h.stream_id, stream);
        assert_eq!(h.contract_version, CONTRACT_VERSION);
        assert_eq!(ranges, &scan.ranges, "frame {k}: ranges exactly as in the csv");
        assert_eq!(h.stamp_ns, (scan.time * 1e9) as u64);
        assert_eq!(h.frame_id.as_str(), "laser");
        assert_eq!(h.shape.dims(), &[768]);
        assert_eq!(h.sensor.n_beams, 768);
        assert!((h.sensor.fov_rad.to_degrees() - 269.6484450036514).abs() < 1e-9);
        assert!((h.sensor.angle_min + h.sensor.fov_rad / 2.0).abs() < 1e-12, "beam 0 is the rightmost");
        assert!((h.sensor.rate_hz - 7.5).abs() < 1e-12);
        assert_eq!(h.odom.valid, 0, "leigh recordings have no odometry");
        let ingest = h.stages[0];
        assert!(ingest.received_ns > 0 && ingest.published_ns >= ingest.received_ns);
        assert_eq!(ingest.dropped, 0);
        assert_eq!(h.stages[1], Default::default(), "later stages not passed yet");
    }
}

#[test]
fn recorded_pace_and_speed_factor_are_kept() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("pace.bag");
    write_scan_bag(&bag, &[4; 20]); // 40 Hz recording, 20 scans = 0.475 s
    let prefix = unique_prefix("pace");
    let (_node, mut input) = subscribe(&prefix, Mode::Lossless);
    let start = std::time::Instant::now();
    let run = replay(&mut input, &["--prefix", &prefix, "--mode", "lossless", "--kind", "bag", "--path", bag.to_str().unwrap(), "--topic", "/scan", "--speed", "0.5"], Duration::ZERO);
    let elapsed = start.elapsed();
    assert!(run.ok, "{}", run.stderr);
    assert!(run.stdout.contains("sent 20 frames"), "{}", run.stdout);
    // At half speed 19 intervals of 25 ms take 0.95 s.
    assert!(elapsed >= Duration::from_millis(900), "replay too fast: {elapsed:?}");
    let got = run.received;
    assert_eq!(got.frames.len(), 20);
    let span = got.frames[19].0.stages[0].received_ns - got.frames[0].0.stages[0].received_ns;
    assert!((900_000_000..1_400_000_000).contains(&span), "frames spread over {span} ns");
}
