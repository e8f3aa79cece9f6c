//! Helpers: unique prefixes, spawning services, subscribing from the test process, bags.

#[path = "../support/shared_data.rs"]
mod shared_data;
pub use shared_data::leigh_dir;

#[path = "../support/processes.rs"]
mod processes;
pub use processes::*;

use drow_io::rosbag::{BagWriter, LaserScan, RosHeader};
use drow_ipc::contract::{Mode, Scans, SensorGeometry, Stage};
use drow_ipc::transport::{Input, Next, StageNode, TransportOptions};
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// This checkout's venv Python (`scripts/setup.sh` makes it), if there is one.
pub fn venv_python() -> Option<PathBuf> {
    Some(PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/.venv/bin/python"))).filter(|p| p.exists())
}

/// A service prefix no other test (or test run) uses.
pub fn unique_prefix(tag: &str) -> String {
    format!("test-{tag}-{}-{}", std::process::id(), drow_ipc::contract::monotonic_ns())
}

/// A consumer outside the pipeline on `prefix`, in `mode`.
pub fn subscribe(prefix: &str, mode: Mode) -> (StageNode, Input<Scans>) {
    let node = StageNode::new(Stage::External, prefix, TransportOptions::with_mode(mode)).expect("node");
    let input = node.input::<Scans>().expect("input");
    (node, input)
}

/// What a consumer collected until end-of-stream.
pub struct Received {
    pub frames: Vec<(drow_ipc::contract::FrameHeader, Vec<f32>)>,
    pub end: Option<drow_ipc::contract::FrameHeader>,
}

/// Receives until end-of-stream or `timeout`, sleeping `per_frame` after each frame (a slow stage).
pub fn collect(input: &mut Input<Scans>, timeout: Duration, per_frame: Duration) -> Received {
    let deadline = Instant::now() + timeout;
    let mut frames = Vec::new();
    while Instant::now() < deadline {
        match input.next(Duration::from_millis(100)).expect("receive") {
            Next::Frame(f) => {
                frames.push((*f.header(), f.payload().to_vec()));
                std::thread::sleep(per_frame);
            }
            Next::EndOfStream(h) => return Received { frames, end: Some(h) },
            Next::Timeout => {}
            Next::Shutdown => panic!("unexpected shutdown"),
        }
    }
    Received { frames, end: None }
}

/// The next frame within `timeout`.
pub fn next_frame(input: &mut Input<Scans>, timeout: Duration) -> Option<drow_ipc::contract::FrameHeader> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if let Next::Frame(f) = input.next(Duration::from_millis(50)).expect("receive") {
            return Some(*f.header());
        }
    }
    None
}

/// `scan-ingest ARGS...` with piped output.
pub fn spawn_ingest(args: &[&str]) -> Child {
    Command::new(bin("scan-ingest"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("scan-ingest starts")
}

/// Runs `scan-ingest ARGS...` to completion: (success, stdout, stderr).
pub fn run_ingest(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(bin("scan-ingest")).args(args).output().expect("scan-ingest runs");
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// What a replay did: exit success, stdout, stderr, and what the subscriber received meanwhile.
pub struct Replay {
    pub ok: bool,
    pub stdout: String,
    pub stderr: String,
    pub received: Received,
}

/// Runs `scan-ingest ARGS...` while `input` collects (as a stage would), sleeping `per_frame`
/// after each frame.
pub fn replay(input: &mut Input<Scans>, args: &[&str], per_frame: Duration) -> Replay {
    let mut child = spawn_ingest(args);
    // Drain the pipes in threads so that a chatty child never blocks on a full pipe.
    let out = child.stdout.take().unwrap();
    let err = child.stderr.take().unwrap();
    let out = std::thread::spawn(move || std::io::read_to_string(out).unwrap_or_default());
    let err = std::thread::spawn(move || std::io::read_to_string(err).unwrap_or_default());
    let received = collect(input, Duration::from_secs(8), per_frame);
    let status = wait_with_timeout(&mut child, Duration::from_secs(5)).expect("scan-ingest exits");
    Replay { ok: status.success(), stdout: out.join().unwrap(), stderr: err.join().unwrap(), received }
}

/// Streams a child's stderr lines into a channel (and echoes them for failing-test logs).
pub fn stderr_lines(child: &mut Child) -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel();
    let stderr = child.stderr.take().expect("piped stderr");
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr).lines().map_while(Result::ok) {
            eprintln!("child: {line}");
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

/// Waits for a line containing `needle`; returns it.
pub fn wait_for_line(rx: &mpsc::Receiver<String>, needle: &str, timeout: Duration) -> Option<String> {
    let deadline = Instant::now() + timeout;
    loop {
        let left = deadline.checked_duration_since(Instant::now())?;
        match rx.recv_timeout(left) {
            Ok(line) if line.contains(needle) => return Some(line),
            Ok(_) => {}
            Err(_) => return None,
        }
    }
}

/// A LaserScan of `n` beams over 4 rad at 40 Hz with recognisable ranges (`1 + seq/100 + i/1000`).
pub fn laser_scan(seq: u32, n: usize) -> LaserScan {
    let geometry = SensorGeometry::centred(n, 4.0, 40.0, 20.0);
    let header = RosHeader { seq, stamp_ns: 1_700_000_000_000_000_000 + seq as u64 * 25_000_000, frame_id: "laser".into() };
    let ranges: Vec<f32> = (0..n).map(|i| 1.0 + seq as f32 * 0.01 + i as f32 / 1000.0).collect();
    LaserScan::from_drow(header, &geometry, &ranges)
}

/// Writes a bag with topic `/scan`: one scan per entry of `beams` (its beam count), 40 Hz.
pub fn write_scan_bag(path: &Path, beams: &[usize]) -> Vec<u8> {
    let mut w = BagWriter::new();
    let c = w.connection::<LaserScan>("/scan");
    for (i, &n) in beams.iter().enumerate() {
        let s = laser_scan(i as u32, n);
        w.message(c, s.header.stamp_ns, s.encode());
    }
    let bytes = w.to_bytes();
    std::fs::write(path, &bytes).expect("bag written");
    bytes
}

/// The model the service tests run (`models/drow3-t1.onnx`), or `None` (after saying so).
pub fn model_path() -> Option<PathBuf> {
    let p = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/models/drow3-t1.onnx"));
    if p.exists() {
        Some(p)
    } else {
        eprintln!("SKIPPED: {} is absent (the trained model)", p.display());
        None
    }
}
