//! DR-SPAAM end to end through the real components: `drow dataset export --scan-history`
//! -> `train.py --smoke` on whole scans -> the exported one-scan step matches PyTorch's
//! sequence in the Rust runtime, which keeps the memory between scans -> `drow detect` and
//! `drow bench`; what a memory model cannot do is refused with a clear error.

use drow_core::dataset::load_sequences;
use drow_runtime::detector::Detector;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use super::common::{bin, drow_err, drow_ok, load, python, repo, signal, smoke, wait_with_timeout, KillOnDrop};
use super::parity::check_parity;

const HISTORY: usize = 3;

fn s(p: &Path) -> String {
    p.to_str().unwrap().to_string()
}

/// The smoke run's simulated data exported as whole scans and a DR-SPAAM model trained on them.
fn spaam_model() -> &'static PathBuf {
    static MODEL: OnceLock<PathBuf> = OnceLock::new();
    MODEL.get_or_init(|| {
        let base = smoke();
        let dir = base.dir.join("spaam");
        let (shards, out) = (dir.join("scans"), dir.join("model"));
        let history = HISTORY.to_string();
        let stdout = drow_ok(&["dataset", "export", "--data", &s(&base.data), "--out", &s(&shards), "--time-steps", "1", "--scan-history", &history]);
        assert!(stdout.contains("whole scans, history 3"), "{stdout}");
        let train = Command::new(python())
            .arg(repo().join("scripts/train/train.py"))
            .args(["--shards", &s(&shards), "--out", &s(&out), "--smoke", "--threads", "1", "--width", "0.25"])
            .env("OMP_NUM_THREADS", "1")
            .output()
            .expect("the training Python runs");
        let log = format!("{}\n{}", String::from_utf8_lossy(&train.stderr), String::from_utf8_lossy(&train.stdout));
        assert!(train.status.success(), "train.py --smoke on scan shards failed:\n{log}");
        assert!(log.contains("fusion spaam"), "{log}");
        out.join(format!("dr-spaam-t{HISTORY}-w25.onnx"))
    })
}

#[test]
fn the_exported_steps_with_their_memory_match_pytorch_over_a_scan_sequence() {
    let model = spaam_model();
    let m = load(model).unwrap();
    assert!(m.has_memory());
    assert_eq!(m.meta().memory.as_ref().map(|s| s.time_steps), Some(HISTORY));
    check_parity(model);
    // The int8 step (calibrated with the memory) within the deviation its export measured.
    let int8 = model.with_file_name(format!("dr-spaam-t{HISTORY}-w25-int8.onnx"));
    assert_eq!(load(&int8).unwrap().meta().quantization.as_deref(), Some("int8-qdq"));
    check_parity(&int8);
}

/// The parity file's real scan sequence: beams, samples per cutout, and the cutouts of each scan
/// back to back (`n * samples` floats each).
fn parity_scans() -> (usize, usize, Vec<f32>) {
    let input = drow_io::npy::read(spaam_model().with_file_name(format!("dr-spaam-t{HISTORY}-w25.parity-input.npy"))).unwrap();
    (input.shape[2], input.shape[3], input.to_f32())
}

/// One step of `m` on `scan`'s `n` beams: the probabilities, then the votes.
fn step(m: &mut drow_runtime::model::DrowModel, scan: &[f32], n: usize) -> Vec<f32> {
    let (mut p, mut v) = (vec![0f32; n * 4], vec![0f32; n * 2]);
    m.infer(scan, n, &mut p, &mut v).unwrap();
    p.into_iter().chain(v).collect()
}

#[test]
fn the_memory_carries_the_past_and_a_reset_forgets_it() {
    let mut m = load(spaam_model()).unwrap();
    let (n, samples, data) = parity_scans();
    let scans: Vec<&[f32]> = data.chunks_exact(n * samples).collect();
    let alone = step(&mut m, scans[HISTORY - 1], n);
    m.reset_memory();
    step(&mut m, scans[0], n);
    let after_another = step(&mut m, scans[HISTORY - 1], n);
    assert_ne!(alone, after_another, "the scan before changes the outputs through the memory");
    m.reset_memory();
    assert_eq!(step(&mut m, scans[HISTORY - 1], n), alone, "after a reset the scan is a sequence's first again");
    // A scan of another beam count starts a new memory instead of failing.
    let fewer = n - 5;
    assert!(step(&mut m, &scans[0][..fewer * samples], fewer).iter().all(|x| x.is_finite()));
}

#[test]
fn a_rows_detections_do_not_depend_on_which_rows_are_asked_for() {
    let data = smoke().data.join("test");
    let seq = &load_sequences(&[data], None).unwrap()[0];
    let mut detector = Detector::new(load(spaam_model()).unwrap(), None).unwrap();
    let all: Vec<usize> = (0..8).collect();
    let every = detector.detect_rows(seq, &all).unwrap();
    let stamp = seq.scans[7].seq;
    let last_of_all: Vec<_> = every.iter().filter(|d| d.seq == stamp).cloned().collect();
    // Asked alone, row 7 still runs rows 0-6 through the memory first.
    assert_eq!(detector.detect_rows(seq, &[7]).unwrap(), last_of_all);
    assert_eq!(detector.detect_rows(seq, &[3, 7]).unwrap().into_iter().filter(|d| d.seq == stamp).collect::<Vec<_>>(), last_of_all);
}

#[test]
fn detect_and_bench_run_it_and_a_beam_gate_is_refused() {
    let model = s(spaam_model());
    let test = s(&smoke().data.join("test"));
    let dets = smoke().dir.join("spaam/dets.jsonl");
    let out = drow_ok(&["detect", "--model", &model, "--data", &test, "--out", &s(&dets), "--threads", "1"]);
    assert!(dets.exists(), "{out}");
    let bench = drow_ok(&["bench", "--models", &model, "--threads", "1", "--frames", "3"]);
    assert!(bench.contains("dr-spaam"), "{bench}");
    let e = drow_err(&["detect", "--model", &model, "--data", &test, "--out", &s(&dets), "--gate", "0.1,1.0"]);
    assert!(e.contains("DR-SPAAM") && e.contains("beam gate"), "{e}");
    let e = drow_err(&["tune-gate", "--model", &model, "--data", &test]);
    assert!(e.contains("DR-SPAAM"), "{e}");
}

#[test]
fn a_memory_claimed_by_the_metadata_must_be_in_the_network_and_the_other_way_round() {
    use drow_core::model::METADATA_KEY;
    use drow_io::onnx_props::{read_metadata, rewrite_metadata};
    let meta = |path: &Path| -> serde_json::Value {
        let text = read_metadata(path).unwrap().into_iter().find(|(k, _)| k == METADATA_KEY).unwrap().1;
        serde_json::from_str(&text).unwrap()
    };
    let (single, spaam) = (&smoke().fp32, spaam_model());
    let dir = smoke().dir.join("spaam");
    // A single-beam network whose metadata claims DR-SPAAM's memory.
    let mut claims = meta(single);
    claims["fusion"] = "spaam".into();
    claims["memory"] = meta(spaam)["memory"].clone();
    let bad = dir.join("claims-memory.onnx");
    rewrite_metadata(single, &bad, METADATA_KEY, Some(&claims.to_string())).unwrap();
    let e = load(&bad).err().expect("refused").to_string();
    assert!(e.contains("claims-memory.onnx") && e.contains("disagrees with its metadata"), "{e}");
    // A DR-SPAAM network whose metadata says it is a single-scan DROW3.
    let mut denies = meta(spaam);
    denies["fusion"] = "none".into();
    denies.as_object_mut().unwrap().remove("memory");
    let bad = dir.join("denies-memory.onnx");
    rewrite_metadata(spaam, &bad, METADATA_KEY, Some(&denies.to_string())).unwrap();
    let e = load(&bad).err().expect("refused").to_string();
    assert!(e.contains("denies-memory.onnx") && e.contains("disagrees with its metadata"), "{e}");
}

/// The real inference-worker process over iceoryx2 keeps the memory across the frames of a
/// stream (bridging a gap of dropped frames), and starts it afresh on a frame that does not follow
/// the last one (a re-send after a downstream restart) and on another stream (a restarted source).
#[test]
fn the_inference_worker_keeps_the_memory_in_order_and_restarts_it_on_a_resend_or_a_new_stream() {
    use drow_ipc::contract::{Cutouts, FrameHeader, Predictions, SensorGeometry, Stage, TensorShape};
    use drow_ipc::transport::{Next, StageNode, TransportOptions};
    use std::process::Stdio;
    use std::time::{Duration, Instant};
    let model = spaam_model();
    let (n, samples, data) = parity_scans();
    let scans: Vec<&[f32]> = data.chunks_exact(n * samples).collect();
    // What the runtime gives in process for the sequence scans 0, 1, 2.
    let mut m = load(model).unwrap();
    let in_process: Vec<Vec<f32>> = scans.iter().map(|scan| step(&mut m, scan, n)).collect();

    let prefix = format!("test-spaam-worker-{}-{}", std::process::id(), drow_ipc::contract::monotonic_ns());
    let builder = StageNode::new(Stage::CutoutBuilder, &prefix, TransportOptions::default()).unwrap();
    let mut out = builder.output::<Cutouts>(n * samples).unwrap();
    let consumer = StageNode::new(Stage::External, &prefix, TransportOptions::default()).unwrap();
    let mut predictions = consumer.input::<Predictions>().unwrap();
    let mut child = KillOnDrop(
        std::process::Command::new(bin("inference-worker"))
            .args(["--prefix", &prefix, "--model", &s(model), "--threads", "1"])
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap(),
    );
    assert!(out.wait_for_subscribers(1, Duration::from_secs(15)).unwrap(), "the worker subscribed");
    std::thread::sleep(Duration::from_millis(300));
    let mut infer = |stream: u64, frame: u64, scan: usize| -> Vec<f32> {
        let mut h = FrameHeader::new(stream, frame, frame, 0, SensorGeometry::centred(n, 4.0, 10.0, 20.0));
        h.shape = TensorShape::cutouts(n, 1, samples);
        out.publish_slice(&h, scans[scan]).unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            if let Next::Frame(f) = predictions.next(Duration::from_millis(50)).unwrap() {
                assert_eq!((f.header().stream_id, f.header().frame), (stream, frame));
                return f.payload().to_vec();
            }
        }
        panic!("no prediction for stream {stream} frame {frame}");
    };
    let close = |a: &[f32], b: &[f32]| a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-5);
    let first: Vec<Vec<f32>> = (0..HISTORY).map(|i| infer(1, i as u64, i)).collect();
    for (i, (got, want)) in first.iter().zip(&in_process).enumerate() {
        assert!(close(got, want), "frame {i} differs from the in-process memory");
    }
    // Scan 0 again as the next frame: the memory of scans 0-2 changes its outputs.
    assert!(!close(&infer(1, HISTORY as u64, 0), &first[0]), "the memory carries the past");
    // The same frames re-sent: the memory restarts, so they give what they gave the first time.
    for i in 0..HISTORY {
        assert!(close(&infer(1, i as u64, i), &first[i]), "re-sent frame {i} ran on a stale memory");
    }
    // A restarted source (another stream) whose frame numbers go on rising also restarts it.
    assert!(close(&infer(2, 100, 0), &first[0]), "a new stream ran on the old stream's memory");
    assert!(close(&infer(2, 101, 1), &first[1]));
    // A gap (frame 102 dropped upstream) is bridged: scan 2 still follows scans 0 and 1.
    assert!(close(&infer(2, 103, 2), &first[2]), "a gap of dropped scans restarted the memory");

    signal(child.id(), libc::SIGTERM);
    assert!(wait_with_timeout(&mut child.0, Duration::from_secs(5)).expect("stops on SIGTERM").success());
    let stdout = std::io::read_to_string(child.0.stdout.take().unwrap()).unwrap();
    assert!(stdout.contains("published 10"), "{stdout}");
}
