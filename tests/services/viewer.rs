//! The viewer with real clients: Foxglove's own WebSocket client library (npm
//! `@foxglove/ws-protocol`, in Node) subscribes to `drow demo --view` and decodes every channel
//! with the schemas the server advertised; `drow view`'s page loads in headless Chromium and
//! draws the scan (the screenshot's pixels say so); `drow record` of a lossless replay holds
//! every frame, reads back in the `mcap` Python package and in `drow` (replay, `drow eval`,
//! `drow detect`)
//! exactly as the set published it.

use crate::common::*;
use drow_core::dataset::Sequence;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const CLIENTS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/support/viewer-client");
const READER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/support/read_recording.py");

/// Node.js (the system's, or the one `scripts/setup.sh` put into .venv) with the clients'
/// packages installed (`npm ci` there), or `None` after saying why.
fn node_clients() -> Option<(PathBuf, PathBuf)> {
    let venv_node = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/node");
    let works = |p: &Path| Command::new(p).arg("--version").output().is_ok_and(|o| o.status.success());
    let node = [PathBuf::from("node"), venv_node].into_iter().find(|p| works(p));
    let installed = Path::new(CLIENTS).join("node_modules/@foxglove/ws-protocol").exists();
    match node {
        Some(node) if installed => Some((node, PathBuf::from(CLIENTS))),
        _ => {
            eprintln!("SKIPPED the viewer's client tests: no Node.js with {CLIENTS}/node_modules (run scripts/setup.sh)");
            None
        }
    }
}

/// Debian's Chromium, or `$CHROMIUM`.
fn chromium() -> Option<PathBuf> {
    let candidates = std::env::var_os("CHROMIUM").map(PathBuf::from).into_iter().chain(["/usr/bin/chromium", "/usr/bin/chromium-browser"].map(PathBuf::from));
    let found = candidates.into_iter().find(|p| p.exists());
    if found.is_none() {
        eprintln!("SKIPPED the page's browser test: no Chromium (scripts/setup.sh installs Debian's chromium where it can, or set CHROMIUM)");
    }
    found
}

/// `drow demo --view` on free ports, with the URLs it printed.
struct Demo {
    child: Child,
    ws: String,
    page: String,
}

impl Demo {
    fn start() -> Option<Self> {
        let mut child = Command::new(bin("drow"))
            .args(["demo", "--duration", "60", "--view", "--ws", "127.0.0.1:0", "--page", "127.0.0.1:0"])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
        let line = lines.by_ref().map_while(Result::ok).find(|l| l.contains("view it at")).expect("drow demo --view prints where to view it");
        // Keep reading the frame lines so the demo never blocks on a full pipe.
        std::thread::spawn(move || lines.for_each(drop));
        let word_after = |key: &str| line.split(key).nth(1).and_then(|r| r.split_whitespace().next()).map(|w| w.trim_end_matches(')').to_string());
        let (page, ws) = (word_after("view it at ").unwrap(), word_after("open connection ").unwrap());
        Some(Demo { child, ws, page })
    }
}

impl Drop for Demo {
    fn drop(&mut self) {
        signal(self.child.id(), libc::SIGINT);
        let stopped = wait_with_timeout(&mut self.child, Duration::from_secs(15));
        if stopped.is_none() {
            let _ = self.child.kill();
        }
    }
}

fn node_json((node, dir): &(PathBuf, PathBuf), args: &[&str]) -> serde_json::Value {
    let out = Command::new(node).current_dir(dir).args(args).output().unwrap();
    assert!(out.status.success(), "node {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("node {args:?} printed no JSON ({e}): {}", String::from_utf8_lossy(&out.stdout)))
}

/// Pixels of the page's scan colour in a PNG screenshot.
fn scan_coloured_pixels(png_path: &Path) -> usize {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(png_path).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.color_type.samples();
    // SCAN_COLOUR in page.html: #00e5ff.
    buf[..info.buffer_size()].chunks(channels).filter(|p| p[0] == 0x00 && p[1] == 0xe5 && p[2] == 0xff).count()
}

#[test]
fn foxglove_clients_and_the_page_in_a_browser_see_the_demo_live() {
    let Some(clients) = node_clients() else { return };
    let Some(demo) = Demo::start() else { return };

    // Foxglove's client library: every channel advertised with its schema, every message decodes.
    let summary = node_json(&clients, &["foxglove_client.mjs", &demo.ws, "4"]);
    assert_eq!(summary["errors"], serde_json::json!([]), "{summary}");
    assert_eq!(summary["server"], "drow");
    let prefix = summary["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find_map(|c| c["topic"].as_str().and_then(|t| t.strip_suffix("/scan")).map(str::to_owned))
        .expect("a scan channel");
    let expected = [
        ("scan", "protobuf", "foxglove.LaserScan"),
        ("scan_info", "json", "drow.ScanInfo"),
        ("detections", "protobuf", "foxglove.SceneUpdate"),
        ("detection_records", "json", "drow.Detections"),
        ("latency", "json", "drow.Latency"),
        ("tracks", "protobuf", "foxglove.SceneUpdate"),
        ("track_records", "json", "drow.Tracks"),
    ];
    for (name, encoding, schema) in expected {
        let topic = format!("{prefix}/{name}");
        let c = summary["channels"].as_array().unwrap().iter().find(|c| c["topic"] == topic.as_str());
        let c = c.unwrap_or_else(|| panic!("no channel {topic}: {}", summary["channels"]));
        assert_eq!((c["encoding"].as_str(), c["schemaName"].as_str()), (Some(encoding), Some(schema)), "{topic}");
    }
    assert!(summary["channels"].as_array().unwrap().iter().any(|c| c["topic"] == "/tf" && c["schemaName"] == "foxglove.FrameTransforms"));
    let count = |name: &str| summary["counts"][format!("{prefix}/{name}")].as_u64().unwrap_or(0);
    assert!(count("scan") >= 10, "scans in 4 s of a 12.5 Hz scanner: {}", summary["counts"]);
    assert!(count("detections") >= 3 && count("detection_records") >= 3 && count("track_records") >= 3, "{}", summary["counts"]);
    let first = &summary["first"];
    assert_eq!(first[format!("{prefix}/scan")]["ranges"].as_array().map(Vec::len), Some(450), "an S300 scan of 450 beams");
    let scene = &first[format!("{prefix}/detections")];
    assert_eq!(scene["deletions"][0]["type"], 1, "each detections update replaces the last: {scene}");
    let records = &first[format!("{prefix}/detection_records")];
    assert!(records["seq"].is_u64() && records["detections"].is_array(), "{records}");
    let latency = &first[format!("{prefix}/latency")];
    assert!(latency["stages"]["inference_worker"]["ms"].as_f64().is_some_and(|ms| ms > 0.0), "{latency}");

    // The built-in page in headless Chromium: it connects, draws the scan, and the screenshot
    // has the scan's points.
    let Some(chromium) = chromium() else { return };
    let dir = tempfile::tempdir().unwrap();
    let shot = std::env::var_os("DROW_VIEW_SCREENSHOT").map(PathBuf::from).unwrap_or_else(|| dir.path().join("view.png"));
    let page = node_json(&clients, &["screenshot.mjs", &demo.page, shot.to_str().unwrap(), chromium.to_str().unwrap()]);
    assert_eq!(page["errors"], serde_json::json!([]), "{page}");
    let seen = &page["seen"];
    assert_eq!(seen["connected"], true, "{page}");
    assert!(seen["scans"].as_u64() >= Some(5) && seen["detectionFrames"].as_u64() >= Some(2), "{page}");
    assert!(seen["points"].as_u64() >= Some(100), "the page drew the scan's returns: {page}");
    let pixels = scan_coloured_pixels(&shot);
    assert!(pixels >= 300, "the screenshot shows the scan: {pixels} pixels of its colour");
}

/// The first `frames` scans of a simulated, fully labelled sequence, saved under `dir`.
fn simulated_sequence(dir: &Path, frames: usize) -> (Sequence, PathBuf) {
    let out = dir.join("sim");
    let ok = Command::new(bin("drow"))
        .args(["sim", "--out", out.to_str().unwrap(), "--sequences", "1", "--frames", &frames.to_string(), "--seed", "11", "--label-every", "1"])
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(ok.success(), "drow sim");
    let csv = std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().path()).find(|p| p.extension().is_some_and(|e| e == "csv")).expect("a sequence");
    let prefix = csv.with_extension("");
    (Sequence::load(&prefix, None).unwrap(), prefix)
}

/// A lossless set of the five stages replaying `sequence` as fast as it goes, with the voting
/// publisher's JSON lines at `dets`; the recorder is the third subscriber of the scans and the
/// second of the detections.
fn lossless_config(dir: &Path, prefix: &str, sequence: &Path, name: &str, dets: &Path) -> PathBuf {
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/drow3-t1-int8.onnx");
    let path = dir.join("set.toml");
    std::fs::write(
        &path,
        format!(
            r#"prefix = "{prefix}"
sensor = "sick-s300"
mode = "lossless"
model = "{model}"
threads = 1
stop_timeout_ms = 3000
[source]
kind = "sequence"
path = "{sequence}"
fast = true
[[stage]]
binary = "scan-ingest"
args = ["{{source}}", "--sensor", "{{sensor}}", "--min-subscribers", "3"]
[[stage]]
binary = "cutout-builder"
args = ["--model", "{{model}}"]
[[stage]]
binary = "inference-worker"
args = ["--model", "{{model}}", "--threads", "{{threads}}"]
[[stage]]
binary = "voting-publisher"
args = ["--model", "{{model}}", "--min-subscribers", "2", "--jsonl", "{dets}", "--sequence-name", "{name}"]
[[stage]]
binary = "tracker"
args = []
"#,
            model = model.display(),
            sequence = sequence.display(),
            dets = dets.display(),
        ),
    )
    .unwrap();
    path
}

fn eval_json(data: &Path, detections: &Path, out: &Path) -> serde_json::Value {
    let run = Command::new(bin("drow"))
        .args(["eval", "--data", data.to_str().unwrap(), "--detections", detections.to_str().unwrap(), "--json", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(run.status.success(), "drow eval {}: {}", detections.display(), String::from_utf8_lossy(&run.stderr));
    serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap()
}

#[test]
fn a_recording_of_a_lossless_replay_reads_back_in_python_and_in_drow_as_the_set_published_it() {
    const FRAMES: usize = 25;
    let dir = tempfile::tempdir().unwrap();
    let (seq, seq_prefix) = simulated_sequence(dir.path(), FRAMES);
    let prefix = unique_prefix("record");
    let (dets, mcap) = (dir.path().join("dets.jsonl"), dir.path().join("run.mcap"));
    let config = lossless_config(dir.path(), &prefix, &seq_prefix, &seq.name, &dets);

    // The recorder subscribes first; the set's lossless publishers wait for it.
    let mut record = Command::new(bin("drow"))
        .args(["record", "--prefix", &prefix, "--mode", "lossless", "--out", mcap.to_str().unwrap(), "--until-end", "--duration", "120"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = stderr_lines(&mut record);
    wait_for_line(&stderr, "drow record:", Duration::from_secs(20)).expect("drow record starts");
    let launch = Command::new(bin("drow")).args(["launch", "--config", config.to_str().unwrap()]).stdout(Stdio::null()).status().unwrap();
    assert!(launch.success(), "the lossless set ran");
    let status = wait_with_timeout(&mut record, Duration::from_secs(30)).expect("drow record ends with the streams");
    let stdout = std::io::read_to_string(record.stdout.take().unwrap()).unwrap();
    assert!(status.success(), "drow record: {stdout}");
    assert!(
        stdout.contains(&format!("{FRAMES} scans, {FRAMES} detection frames, {FRAMES} track updates (the streams ended)")),
        "every frame recorded: {stdout}"
    );

    // drow reads the scans back as they were published: ranges, seq, odometry.
    let scans = drow_io::recording::read_scans(&mcap, None).unwrap();
    assert_eq!((scans.prefix.as_str(), scans.scans.len(), scans.stopped.as_deref()), (prefix.as_str(), FRAMES, None));
    for (recorded, scan) in scans.scans.iter().zip(&seq.scans) {
        assert_eq!(recorded.info.frame.seq, scan.seq);
        assert_eq!(recorded.ranges, scan.ranges, "seq {}: ranges as published", scan.seq);
    }
    for (row, recorded) in scans.scans.iter().enumerate() {
        let (odom, expected) = (recorded.info.odom.expect("the simulator has odometry"), seq.pose_at(row).unwrap());
        assert!((odom.x - expected.translation.x).abs() < 1e-12 && (odom.phi - drow_core::pose::heading(&expected)).abs() < 1e-12, "row {row}");
    }
    // `scan-ingest --kind mcap` replays them.
    let replay_prefix = unique_prefix("record-replay");
    let (_node, mut input) = subscribe(&replay_prefix, drow_ipc::contract::Mode::Lossless);
    let replayed = replay(&mut input, &["--prefix", &replay_prefix, "--mode", "lossless", "--fast", "--kind", "mcap", "--path", mcap.to_str().unwrap()], Duration::ZERO);
    assert!(replayed.ok, "scan-ingest --kind mcap: {}", replayed.stderr);
    assert_eq!(replayed.received.frames.len(), FRAMES);
    for ((h, ranges), scan) in replayed.received.frames.iter().zip(&seq.scans) {
        assert_eq!((h.seq, ranges), (scan.seq, &scan.ranges));
    }

    // `drow eval` scores the recorded detections exactly as the voting publisher's JSON lines.
    let from_recording = eval_json(&seq_prefix, &mcap, &dir.path().join("a.json"));
    let from_jsonl = eval_json(&seq_prefix, &dets, &dir.path().join("b.json"));
    assert_eq!(from_recording, from_jsonl);
    let (_, records, _) = drow_io::recording::read_detections(&mcap, None).unwrap();
    let jsonl = drow_core::detections::read_jsonl(&dets).unwrap();
    assert_eq!(records.iter().map(|r| r.detections.len()).sum::<usize>(), jsonl.len());

    // `drow detect` reads the recording as a sequence and finds what the set found.
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/drow3-t1-int8.onnx");
    let offline = dir.path().join("offline.jsonl");
    let run = Command::new(bin("drow"))
        .args(["detect", "--model", model.to_str().unwrap(), "--data", mcap.to_str().unwrap(), "--out", offline.to_str().unwrap(), "--threads", "1"])
        .output()
        .unwrap();
    assert!(run.status.success(), "drow detect on a recording: {}", String::from_utf8_lossy(&run.stderr));
    let key = |d: &drow_core::detections::Detection| (d.seq, d.x.to_bits(), d.y.to_bits(), d.probs.map(f64::to_bits));
    let offline = drow_core::detections::read_jsonl(&offline).unwrap();
    assert_eq!(offline.iter().map(key).collect::<Vec<_>>(), jsonl.iter().map(key).collect::<Vec<_>>(), "the set's detections, bit for bit");

    // An independent reader: the `mcap` Python package.
    let Some(python) = venv_python().filter(|p| Command::new(p).args(["-c", "import mcap"]).output().is_ok_and(|o| o.status.success())) else {
        eprintln!("SKIPPED the mcap Python read-back: no .venv/bin/python with mcap (run scripts/setup.sh)");
        return;
    };
    let out = Command::new(python).args([READER, mcap.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "read_recording.py: {}", String::from_utf8_lossy(&out.stderr));
    let read: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let channel = |name: &str| &read["channels"][format!("/drow/{prefix}/{name}")];
    assert_eq!(channel("scan")["schema"], "foxglove.LaserScan");
    assert_eq!(channel("scan")["encoding"], "protobuf");
    for name in ["scan", "scan_info", "detections", "detection_records", "latency", "tracks", "track_records"] {
        assert_eq!(channel(name)["count"], FRAMES as u64, "{name}: {}", read["channels"]);
    }
    assert_eq!(read["channels"]["/tf"]["schema"], "foxglove.FrameTransforms");
    let seqs: Vec<u64> = read["detection_seqs"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
    assert_eq!(seqs, seq.scans.iter().map(|s| s.seq).collect::<Vec<_>>(), "every frame's detections, in order");
    assert_eq!(read["first"][format!("/drow/{prefix}/scan_info")]["sensor"]["n_beams"], 450);
}

#[test]
fn recording_over_an_existing_file_or_with_nothing_running_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let existing = dir.path().join("old.mcap");
    std::fs::write(&existing, b"keep me").unwrap();
    let out = Command::new(bin("drow")).args(["record", "--prefix", &unique_prefix("rec-exists"), "--out", existing.to_str().unwrap(), "--duration", "0.2"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("exists already"), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(std::fs::read(&existing).unwrap(), b"keep me", "the old file is untouched");

    let fresh = dir.path().join("new.mcap");
    let started = Instant::now();
    let out = Command::new(bin("drow")).args(["record", "--prefix", &unique_prefix("rec-empty"), "--out", fresh.to_str().unwrap(), "--duration", "0.5"]).output().unwrap();
    assert!(!out.status.success() && started.elapsed() < Duration::from_secs(10));
    assert!(String::from_utf8_lossy(&out.stderr).contains("nothing arrived"), "{}", String::from_utf8_lossy(&out.stderr));
    let e = drow_io::recording::read_scans(&fresh, None).unwrap_err().to_string();
    assert!(e.contains("not a drow recording") || e.contains("no /drow/"), "{e}");
}

#[test]
fn the_viewer_service_serves_a_running_scanner_and_stops_cleanly_on_sigterm() {
    let Some(clients) = node_clients() else { return };
    let prefix = unique_prefix("viewer-svc");
    let mut viewer = Command::new(bin("viewer")).args(["--prefix", &prefix, "--ws", "127.0.0.1:0"]).stderr(Stdio::piped()).spawn().unwrap();
    let lines = stderr_lines(&mut viewer);
    let line = wait_for_line(&lines, "viewer: ws://", Duration::from_secs(20)).expect("the viewer says where it listens");
    let ws = line.split_whitespace().nth(1).unwrap().to_string();
    let ingest = KillOnDrop(spawn_ingest(&["--prefix", &prefix, "--kind", "sim", "--sensor", "sick-s300"]));
    let summary = node_json(&clients, &["foxglove_client.mjs", &ws, "2"]);
    let scans = summary["counts"][format!("/drow/{prefix}/scan")].as_u64().unwrap_or(0);
    assert!(scans >= 5, "scans of a 12.5 Hz simulator in 2 s: {summary}");
    signal(ingest.0.id(), libc::SIGTERM);
    signal(viewer.id(), libc::SIGTERM);
    let status = wait_with_timeout(&mut viewer, Duration::from_secs(10)).expect("the viewer stops on SIGTERM");
    assert!(status.success());
    assert!(wait_for_line(&lines, "viewer: sent", Duration::from_secs(2)).is_some_and(|l| !l.contains("sent 0 scans")));
}
