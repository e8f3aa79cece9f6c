//! Malformed input: a bag without the topic, a truncated bag, a scan whose beam count changes.

use crate::common::*;
use drow_ipc::contract::Mode;
use std::time::Duration;

#[test]
fn a_missing_topic_is_one_line_listing_the_topics_present() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("m.bag");
    write_scan_bag(&bag, &[4; 3]);
    let (ok, _, err) = run_ingest(&["--prefix", &unique_prefix("topic"), "--kind", "bag", "--path", bag.to_str().unwrap(), "--topic", "/front_scan"]);
    assert!(!ok);
    let lines: Vec<&str> = err.lines().filter(|l| l.contains("error")).collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(lines[0].contains("m.bag") && lines[0].contains("'/front_scan'") && lines[0].contains("/scan (sensor_msgs/LaserScan)"), "{err}");
}

#[test]
fn a_truncated_bag_replays_the_complete_scans_and_says_where_it_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full.bag");
    let bytes = write_scan_bag(&full, &[32; 30]);
    let cut = dir.path().join("cut.bag");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let prefix = unique_prefix("truncated");
    let (_node, mut input) = subscribe(&prefix, Mode::Lossless);
    let run = replay(&mut input, &["--prefix", &prefix, "--mode", "lossless", "--fast", "--kind", "bag", "--path", cut.to_str().unwrap(), "--topic", "/scan"], Duration::ZERO);
    let (out, err) = (run.stdout, run.stderr);
    assert!(run.ok, "{err}");
    assert!(err.contains("damaged") && err.contains("stopped at byte"), "{err}");
    let got = run.received;
    let n = got.frames.len();
    assert!((10..30).contains(&n), "{n} complete scans before the cut");
    assert_eq!(got.end.expect("end-of-stream").frame, n as u64);
    assert!(out.contains(&format!("sent {n} frames")), "{out}");
    for (k, (h, ranges)) in got.frames.iter().enumerate() {
        assert_eq!(h.seq, k as u64);
        assert_eq!(ranges, &laser_scan(k as u32, 32).to_drow(), "scan {k} intact");
    }
}

#[test]
fn a_scan_whose_beam_count_changes_is_skipped_counted_and_logged() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("beams.bag");
    let mut beams = vec![12; 10];
    beams[4] = 11;
    write_scan_bag(&bag, &beams);
    let prefix = unique_prefix("beams");
    let (_node, mut input) = subscribe(&prefix, Mode::Lossless);
    let run = replay(&mut input, &["--prefix", &prefix, "--mode", "lossless", "--fast", "--kind", "bag", "--path", bag.to_str().unwrap(), "--topic", "/scan"], Duration::ZERO);
    let (out, err) = (run.stdout, run.stderr);
    assert!(run.ok, "{err}");
    assert!(err.contains("scan seq 4 has 11 beams but the stream has 12; skipped"), "{err}");
    assert!(out.contains("sent 9 frames") && out.contains("dropped 1"), "{out}");
    let got = run.received;
    let seqs: Vec<u64> = got.frames.iter().map(|(h, _)| h.seq).collect();
    assert_eq!(seqs, [0, 1, 2, 3, 5, 6, 7, 8, 9]);
    assert!(got.frames.iter().all(|(h, r)| r.len() == 12 && h.shape.dims() == [12]));
    assert_eq!(got.frames[3].0.stages[0].dropped, 0);
    assert_eq!(got.frames[4].0.stages[0].dropped, 1, "the skip is reported downstream");
    assert_eq!(input.stats().dropped, 0, "frame numbers have no gap: nothing was lost in transport");
}
