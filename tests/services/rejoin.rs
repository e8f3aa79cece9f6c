//! A killed publisher process and a restarted one: the subscriber keeps receiving, the gap is
//! counted; scan-ingest stops cleanly on SIGTERM.

use crate::common::*;
use drow_ipc::contract::Mode;
use std::time::{Duration, Instant};

#[test]
fn a_killed_and_restarted_publisher_is_rejoined_and_the_gap_counted() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("r.bag");
    write_scan_bag(&bag, &[16; 40]);
    let prefix = unique_prefix("rejoin");
    let args = ["--prefix", prefix.as_str(), "--kind", "bag", "--path", bag.to_str().unwrap(), "--topic", "/scan", "--loop"];
    let (_node, mut input) = subscribe(&prefix, Mode::Realtime);
    let mut first = spawn_ingest(&args);
    let a = next_frame(&mut input, Duration::from_secs(5)).expect("first publisher's frames");
    for _ in 0..5 {
        next_frame(&mut input, Duration::from_secs(1)).expect("frames keep coming");
    }
    signal(first.id(), libc::SIGKILL);
    first.wait().unwrap();
    let killed_at = Instant::now();
    std::thread::sleep(Duration::from_millis(500));
    let mut second = spawn_ingest(&args);
    let deadline = Instant::now() + Duration::from_secs(5);
    let b = loop {
        let h = next_frame(&mut input, Duration::from_secs(1)).expect("the restarted publisher's frames arrive");
        if h.stream_id != a.stream_id {
            break h;
        }
        assert!(Instant::now() < deadline, "no frame of the new stream");
    };
    let outage = killed_at.elapsed().as_secs_f64();
    let stats = input.stats();
    assert_eq!(stats.restarts, 1, "{stats:?}");
    // 40 Hz over >= 0.5 s of outage: at least ~15 frames lost, counted from the sensor rate.
    assert!(stats.dropped >= 15 && (stats.dropped as f64) <= outage * 40.0 + 45.0, "{stats:?} over {outage:.2} s");
    assert!(b.frame < 40, "the new stream starts over");
    for _ in 0..5 {
        next_frame(&mut input, Duration::from_secs(1)).expect("and keeps coming");
    }

    signal(second.id(), libc::SIGTERM);
    let status = wait_with_timeout(&mut second, Duration::from_secs(3)).expect("scan-ingest stops on SIGTERM");
    assert!(status.success());
    let out = std::io::read_to_string(second.stdout.take().unwrap()).unwrap();
    assert!(out.contains("sent ") && out.contains("dropped 0"), "summary at exit: {out}");
}
