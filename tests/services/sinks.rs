//! The voting publisher's UDP sink over a real loopback socket: one JSON datagram per frame,
//! carrying the same detections as its JSON-lines sink.

use crate::pipeline::{lossless_replay, ROWS};
use drow_core::detections::Detection;
use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Receives datagrams on a thread of its own (the socket buffer alone may not hold a whole
/// replay) until `stop`, then takes what is still queued.
fn receive(socket: UdpSocket, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<Vec<serde_json::Value>> {
    std::thread::spawn(move || {
        socket.set_read_timeout(Some(Duration::from_millis(100))).unwrap();
        let mut buf = vec![0u8; 65_536];
        let mut out = Vec::new();
        loop {
            match socket.recv(&mut buf) {
                Ok(n) => {
                    let text = std::str::from_utf8(&buf[..n]).expect("a datagram is UTF-8");
                    out.push(serde_json::from_str(text).unwrap_or_else(|e| panic!("datagram {} is not JSON ({e}): {text}", out.len())));
                }
                Err(_) if stop.load(Ordering::Relaxed) => return out,
                Err(_) => {}
            }
        }
    })
}

#[test]
fn the_udp_sink_sends_one_datagram_per_frame_with_the_json_lines_detections() {
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let target = socket.local_addr().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let receiver = receive(socket, stop.clone());
    let run = lossless_replay("udp", 1, &format!(r#", "--udp", "{target}""#), false);
    stop.store(true, Ordering::Relaxed);
    let datagrams = receiver.join().unwrap();
    let Some(run) = run else { return };
    assert_eq!(datagrams.len(), ROWS, "one datagram per frame");
    assert!(!run.jsonl.is_empty(), "something to compare");
    let stream_id = run.frames[0].0.stream_id;
    for (k, (d, scan)) in datagrams.iter().zip(&run.seq.scans).enumerate() {
        assert_eq!(d["prefix"], run.prefix.as_str());
        assert_eq!((d["stream_id"].as_u64(), d["frame"].as_u64(), d["seq"].as_u64()), (Some(stream_id), Some(k as u64), Some(scan.seq)), "datagram {k}");
        assert_eq!(d["stamp_ns"].as_u64(), Some((scan.time * 1e9) as u64));
        assert_eq!(d["frame_id"], "laser");
        let sent = d["detections"].as_array().unwrap_or_else(|| panic!("datagram {k}: no detections array: {d}"));
        let lines: Vec<&Detection> = run.jsonl.iter().filter(|l| l.seq == scan.seq).collect();
        assert_eq!(sent.len(), lines.len(), "datagram {k}: detection count");
        for (s, l) in sent.iter().zip(lines) {
            let f = |key: &str| s[key].as_f64().unwrap_or_else(|| panic!("datagram {k}: {key} missing: {s}"));
            assert!((f("x") - l.x).abs() < 1e-5 && (f("y") - l.y).abs() < 1e-5, "datagram {k}: {s} vs {l:?}");
            assert!((f("x_ros") - l.y).abs() < 1e-5 && (f("y_ros") + l.x).abs() < 1e-5, "datagram {k}: ROS frame: {s}");
            for c in 0..4 {
                assert!((s["probs"][c].as_f64().unwrap() - l.probs[c]).abs() < 1e-6, "datagram {k}: {s} vs {l:?}");
            }
            assert!((f("confidence") - (l.probs[1] + l.probs[2] + l.probs[3])).abs() < 1e-6, "datagram {k}: foreground sum: {s}");
            assert_eq!(s["votes"].as_u64(), l.votes.map(u64::from), "datagram {k}");
            let best = (1..4).max_by(|&a, &b| l.probs[a].total_cmp(&l.probs[b])).unwrap();
            assert_eq!(s["class"].as_u64(), Some(best as u64), "datagram {k}: most probable foreground class");
        }
    }
}
