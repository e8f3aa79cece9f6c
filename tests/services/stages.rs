//! Malformed input at the middle services' boundaries: a model file that is not ONNX, cutout
//! parameters that disagree with the model, a scan whose beam count changes mid-stream, cutouts
//! of the wrong shape. Each is a clear error or a counted, logged refusal — never garbage.

use crate::common::*;
use drow_ipc::contract::FrameHeader;
use drow_ipc::contract::{Cutouts, Scans, SensorGeometry, Stage, TensorShape};
use drow_ipc::transport::{Next, StageNode, TransportOptions};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn run_stage(binary: std::path::PathBuf, args: &[&str]) -> (bool, String) {
    let out = Command::new(binary).args(args).output().expect("stage runs");
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn a_model_file_that_is_not_onnx_is_one_clear_line_from_every_stage_that_loads_it() {
    let dir = tempfile::tempdir().unwrap();
    let bogus = dir.path().join("bogus.onnx");
    std::fs::write(&bogus, b"definitely not a protobuf").unwrap();
    let m = bogus.to_str().unwrap();
    let prefix = unique_prefix("bogus");
    for name in ["cutout-builder", "inference-worker", "voting-publisher"] {
        let (ok, err) = run_stage(bin(name), &["--prefix", &prefix, "--model", m]);
        assert!(!ok, "{name} must refuse it");
        let lines: Vec<&str> = err.lines().filter(|l| l.contains("error")).collect();
        assert_eq!(lines.len(), 1, "{name}: {err}");
        assert!(lines[0].starts_with(&format!("{name}: error:")) && lines[0].contains("bogus.onnx") && lines[0].contains("not an ONNX model"), "{name}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    let (ok, err) = run_stage(bin("inference-worker"), &["--prefix", &prefix, "--model", dir.path().join("none.onnx").to_str().unwrap()]);
    assert!(!ok && err.contains("none.onnx") && err.contains("does not exist"), "{err}");
}

#[test]
fn cutout_parameters_that_disagree_with_the_model_are_refused() {
    let Some(model) = model_path() else { return };
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("cutouts.toml");
    std::fs::write(&cfg, "time_steps = 5\n").unwrap();
    let (ok, err) = run_stage(
        bin("cutout-builder"),
        &["--prefix", &unique_prefix("cutcfg"), "--model", model.to_str().unwrap(), "--cutout-config", cfg.to_str().unwrap()],
    );
    assert!(!ok);
    assert!(err.contains("drow3-t1.onnx") && err.contains("trained on cutouts") && err.contains("\"time_steps\":5"), "{err}");
}

/// Publishes `ranges` as frame `frame` of `stream` (as scan-ingest would).
fn publish_scan(out: &mut drow_ipc::transport::Output<Scans>, stream: u64, frame: u64, n: usize) {
    let mut h = FrameHeader::new(stream, frame, frame, 0, SensorGeometry::centred(n, 4.0, 10.0, 20.0));
    h.shape = TensorShape::scan(n);
    h.stages[0].received_ns = drow_ipc::contract::monotonic_ns();
    let ranges: Vec<f32> = (0..n).map(|i| 2.0 + (i % 5) as f32 * 0.1).collect();
    out.publish_slice(&h, &ranges).unwrap();
}

fn wait_subscribers<T: drow_ipc::contract::Topic>(out: &drow_ipc::transport::Output<T>, n: usize) {
    assert!(out.wait_for_subscribers(n, Duration::from_secs(15)).unwrap(), "the stage subscribed");
    std::thread::sleep(Duration::from_millis(300));
}

#[test]
fn a_scan_whose_beam_count_changes_mid_stream_is_refused_by_the_cutout_builder_and_counted() {
    let Some(model) = model_path() else { return };
    let prefix = unique_prefix("midstream");
    let ingest = StageNode::new(Stage::ScanIngest, &prefix, TransportOptions::default()).unwrap();
    let mut scans = ingest.output::<Scans>(16).unwrap();
    let consumer = StageNode::new(Stage::External, &prefix, TransportOptions::default()).unwrap();
    let mut cutouts = consumer.input::<Cutouts>().unwrap();
    let mut child = Command::new(bin("cutout-builder"))
        .args(["--prefix", &prefix, "--model", model.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let lines = stderr_lines(&mut child);
    wait_subscribers(&scans, 1);
    let mut got = Vec::new();
    for (frame, n) in [(0, 16), (1, 16), (2, 20), (3, 16)] {
        publish_scan(&mut scans, 7, frame, n);
        let deadline = Instant::now() + Duration::from_millis(700);
        while Instant::now() < deadline {
            if let Next::Frame(f) = cutouts.next(Duration::from_millis(50)).unwrap() {
                got.push((f.header().frame, f.header().shape.dims().to_vec(), f.payload().len()));
                break;
            }
        }
    }
    assert_eq!(got.iter().map(|g| g.0).collect::<Vec<_>>(), [0, 1, 3], "the 20-beam scan is not turned into cutouts");
    assert!(got.iter().all(|g| g.1 == [16, 1, 48] && g.2 == 16 * 48));
    assert!(wait_for_line(&lines, "refused frame 2", Duration::from_secs(2)).is_some_and(|l| l.contains("geometry changed mid-stream")));
    signal(child.id(), libc::SIGTERM);
    let status = wait_with_timeout(&mut child, Duration::from_secs(3)).expect("stops on SIGTERM");
    assert!(status.success());
    let out = std::io::read_to_string(child.stdout.take().unwrap()).unwrap();
    assert!(out.contains("received 4, published 3") && out.contains("rejected 1"), "{out}");
}

#[test]
fn cutouts_of_the_wrong_shape_are_refused_by_the_inference_worker_and_counted() {
    let Some(model) = model_path() else { return };
    let prefix = unique_prefix("shape");
    let builder = StageNode::new(Stage::CutoutBuilder, &prefix, TransportOptions::default()).unwrap();
    let mut out = builder.output::<Cutouts>(16 * 2 * 48).unwrap();
    let mut child = Command::new(bin("inference-worker"))
        .args(["--prefix", &prefix, "--model", model.to_str().unwrap(), "--threads", "1"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let lines = stderr_lines(&mut child);
    wait_subscribers(&out, 1);
    let mut h = FrameHeader::new(3, 0, 0, 0, SensorGeometry::centred(16, 4.0, 10.0, 20.0));
    h.shape = TensorShape::cutouts(16, 2, 48); // a T=2 tensor for a T=1 model
    out.publish_slice(&h, &vec![0.0; 16 * 2 * 48]).unwrap();
    let line = wait_for_line(&lines, "refused frame 0", Duration::from_secs(5)).expect("refusal logged");
    assert!(line.contains("[16, 2, 48]") && line.contains("T=1"), "{line}");
    signal(child.id(), libc::SIGTERM);
    assert!(wait_with_timeout(&mut child, Duration::from_secs(3)).expect("stops").success());
    let stdout = std::io::read_to_string(child.stdout.take().unwrap()).unwrap();
    assert!(stdout.contains("published 0") && stdout.contains("rejected 1"), "{stdout}");
}
