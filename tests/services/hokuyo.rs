//! `scan-ingest --kind hokuyo` on a scanner that speaks SCIP 2.0: the emulator
//! `tests/support/scip_emulator.py` (written from the protocol specification, not from the Rust
//! reader) over loopback TCP, as the Ethernet models, and over a pseudo-terminal, as the USB
//! models. Its ranges are a known function of its scan number, which it puts in the first step,
//! so every published value is checked; its faults (wrong checksums, a scan cut short, the
//! connection dropped mid-scan, a reboot that refuses connections) must cost scans, counted,
//! never a wrong or stale one.

use crate::common::*;
use drow_ipc::contract::{Mode, SensorGeometry};
use drow_ipc::transport::Next;
use std::collections::BTreeSet;
use std::io::BufRead;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

const EMULATOR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/support/scip_emulator.py");
const NO_RETURN: f32 = 29.96;

/// The emulator needs only Python's standard library.
fn python() -> PathBuf {
    venv_python().unwrap_or_else(|| PathBuf::from("python3"))
}

struct Emulator {
    child: Child,
    events: mpsc::Receiver<String>,
    endpoint: String,
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start_emulator(args: &[&str]) -> Emulator {
    let mut child = Command::new(python())
        .arg(EMULATOR)
        .args(args)
        .stdout(Stdio::piped())
        .spawn()
        .expect("the SCIP emulator starts");
    let (tx, events) = mpsc::channel();
    let stdout = child.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let first = events.recv_timeout(Duration::from_secs(10)).expect("the emulator says where it listens");
    let endpoint = first.split_once(' ').map(|(_, e)| e.to_string()).expect("'tcp PORT' or 'pty PATH'");
    Emulator { child, events, endpoint }
}

/// The emulator's `range_mm`, in metres with DROW's no-return: the test's oracle.
fn expected_range(scan: u64, step: u64, dmin: u64, dmax: u64) -> f32 {
    let mm = if step == 0 {
        dmin + scan % 4000
    } else if step % 97 == 0 {
        1
    } else if step % 101 == 0 {
        dmax + 1
    } else {
        500 + (step * 37 + scan * 11) % (dmax.min(8000) - 500)
    };
    if mm < dmin || mm > dmax { NO_RETURN } else { mm as f32 * 1e-3 }
}

/// The emulator's scan number of a published scan, after checking every range against it.
fn check_scan(ranges: &[f32], dmin: u64, dmax: u64) -> u64 {
    let k = ((ranges[0] * 1000.0).round() as u64) - dmin;
    for (i, &r) in ranges.iter().enumerate() {
        let want = expected_range(k, i as u64, dmin, dmax);
        assert!((r - want).abs() < 1e-6, "scan {k} step {i}: published {r}, the sensor sent {want}");
    }
    k
}

fn assert_geometry(g: &SensorGeometry, beams: u32, angle_min_deg: f64, increment_deg: f64, rate_hz: f64) {
    assert_eq!(g.n_beams, beams);
    assert!((g.angle_min.to_degrees() - angle_min_deg).abs() < 1e-9, "angle_min {}", g.angle_min.to_degrees());
    assert!((g.angle_increment.to_degrees() - increment_deg).abs() < 1e-9);
    assert!((g.rate_hz - rate_hz).abs() < 1e-9);
}

#[test]
fn a_hokuyo_on_tcp_keeps_streaming_through_corrupt_scans_a_dropped_link_and_a_reboot() {
    let emulator = start_emulator(&[
        "--tcp", "--model", "ust-10lx", "--corrupt-every", "9", "--truncate-at", "20", "--drop-at", "40", "--reboot-at", "100",
        "--reboot-s", "1.0", "--max-s", "40",
    ]);
    let address = format!("127.0.0.1:{}", emulator.endpoint);
    let prefix = unique_prefix("hokuyo-tcp");
    let (_node, mut input) = subscribe(&prefix, Mode::Realtime);
    let mut ingest = KillOnDrop(spawn_ingest(&["--prefix", &prefix, "--kind", "hokuyo", "--address", &address]));
    let log = stderr_lines(&mut ingest);

    // (frame, emulator scan) of everything published, until well after the reboot.
    let mut seen: Vec<(u64, u64)> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(25);
    while seen.last().is_none_or(|&(_, k)| k < 170) {
        assert!(Instant::now() < deadline, "scans stopped coming; last {:?}", seen.last());
        if let Next::Frame(f) = input.next(Duration::from_millis(100)).expect("receive") {
            let h = f.header();
            assert_geometry(&h.sensor, 1081, -135.0, 0.25, 40.0);
            assert!((h.sensor.range_max - 30.0).abs() < 1e-9);
            seen.push((h.frame, check_scan(f.payload(), 20, 30000)));
        }
    }
    signal(ingest.id(), libc::SIGINT);
    let status = wait_with_timeout(&mut ingest, Duration::from_secs(5)).expect("scan-ingest stops on SIGINT");
    assert!(status.success(), "{status:?}");
    let summary = std::io::read_to_string(ingest.stdout.take().unwrap()).unwrap();

    let events: Vec<String> = emulator.events.try_iter().collect();
    let bad: BTreeSet<u64> = events
        .iter()
        .filter_map(|e| e.strip_prefix("corrupted ").or(e.strip_prefix("truncated ")).or(e.strip_prefix("dropped ")))
        .map(|k| k.parse().unwrap())
        .collect();
    assert!(bad.len() >= 15, "the emulator did its faults: {bad:?}");
    let published: BTreeSet<u64> = seen.iter().map(|&(_, k)| k).collect();
    assert!(published.is_disjoint(&bad), "a corrupt, truncated or cut scan was published: {:?}", published.intersection(&bad).collect::<Vec<_>>());
    // The scan after a truncated one is lost with it (its start joined the broken block).
    assert!(!published.contains(&21));
    assert!(seen.windows(2).all(|w| w[1].0 > w[0].0 && w[1].1 > w[0].1), "frames and scans only move forward");
    assert!(published.iter().any(|&k| k > 45) && published.iter().any(|&k| k > 105), "scans came again after the drop and the reboot");

    // Lost scans leave gaps in the frame numbers: within a connection from the sensor's clock,
    // across the reboot (1 s, ~40 scans unsent) from the host's.
    let ((f0, k0), (f1, k1)) = (seen[0], *seen.last().unwrap());
    let sensor_scans = k1 - k0;
    let frames = f1 - f0;
    assert!(frames >= sensor_scans + 30, "the reboot's outage counts as lost frames: {frames} frames for {sensor_scans} scans");
    let lost: u64 = summary.split("lost ").nth(1).and_then(|s| s.split_whitespace().next()).and_then(|n| n.parse().ok()).expect(&summary);
    assert!(lost >= bad.len() as u64 + 30, "summary counts the lost scans: {summary}");
    let log: Vec<String> = log.try_iter().collect();
    for needle in ["dropped a scan", "link lost", "reconnected", "retrying in"] {
        assert!(log.iter().any(|l| l.contains(needle)), "the log says {needle:?}: {log:#?}");
    }
}

#[test]
fn a_usb_hokuyo_on_a_serial_port_streams_its_own_geometry() {
    let emulator = start_emulator(&["--pty", "--model", "urg-04lx", "--max-s", "30"]);
    let prefix = unique_prefix("hokuyo-pty");
    let (_node, mut input) = subscribe(&prefix, Mode::Realtime);
    let mut ingest = KillOnDrop(spawn_ingest(&["--prefix", &prefix, "--kind", "hokuyo", "--serial", &emulator.endpoint]));
    let _log = stderr_lines(&mut ingest);
    let mut scans = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(15);
    while scans.len() < 8 {
        assert!(Instant::now() < deadline, "no scans over the serial port");
        if let Next::Frame(f) = input.next(Duration::from_millis(100)).expect("receive") {
            // URG-04LX: steps 44..=725 of 1024, straight ahead at 384, 10 Hz, 5.6 m.
            assert_geometry(&f.header().sensor, 682, (44.0 - 384.0) * 360.0 / 1024.0, 360.0 / 1024.0, 10.0);
            scans.push(check_scan(f.payload(), 20, 5600));
        }
    }
    assert!(scans.windows(2).all(|w| w[1] > w[0]));
    signal(ingest.id(), libc::SIGTERM);
    let status = wait_with_timeout(&mut ingest, Duration::from_secs(5)).expect("scan-ingest stops on SIGTERM");
    assert!(status.success());
}

#[test]
fn a_hokuyo_that_is_not_there_is_retried_and_bad_arguments_are_one_clear_error() {
    let (ok, _, err) = run_ingest(&["--prefix", &unique_prefix("hokuyo-bad"), "--kind", "hokuyo"]);
    assert!(!ok && err.contains("needs either address"), "{err}");
    let (ok, _, err) = run_ingest(&["--prefix", &unique_prefix("hokuyo-bad"), "--kind", "hokuyo", "--address", "no-port-here"]);
    assert!(!ok && err.contains("no-port-here") && err.contains("HOST:PORT"), "{err}");
    let (ok, _, err) = run_ingest(&["--prefix", &unique_prefix("hokuyo-bad"), "--kind", "sim", "--address", "127.0.0.1:1"]);
    assert!(!ok && err.contains("apply to kind = \"hokuyo\" only"), "{err}");

    // Nothing listens on port 1: a robot's PC may boot before its scanner, so it waits.
    let mut ingest = KillOnDrop(spawn_ingest(&["--prefix", &unique_prefix("hokuyo-absent"), "--kind", "hokuyo", "--address", "127.0.0.1:1"]));
    let log = stderr_lines(&mut ingest);
    let line = log.recv_timeout(Duration::from_secs(10)).expect("a log line");
    assert!(line.contains("127.0.0.1:1") && line.contains("retrying in"), "{line}");
    std::thread::sleep(Duration::from_millis(500));
    assert!(ingest.try_wait().unwrap().is_none(), "still waiting for the sensor");
    signal(ingest.id(), libc::SIGINT);
    let status = wait_with_timeout(&mut ingest, Duration::from_secs(5)).expect("a waiting scan-ingest stops on SIGINT");
    assert!(status.success(), "{status:?}");
}
