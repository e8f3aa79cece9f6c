//! The screening network (`drow_core::gate::ScreenSpec`) in the real runtime: the shipped T=1
//! int8 model screens the shipped late-fusion T=5 model. A beam the screen passes gets exactly
//! the full network's output, the others the screen's own output on the beam's current scan;
//! the T=1 cutouts the screen was trained on are the last time step of the T=5 cutouts;
//! `drow tune-gate --screen` writes a screen that `drow detect` then uses.

use drow_core::cutout::CutoutBuilder;
use drow_core::dataset::{Scan, Sequence};
use drow_core::gate::{BeamGate, ScreenSpec, GATED_PROBS};
use drow_core::sensor::SensorProfile;
use drow_io::npy;
use drow_runtime::model::DrowModel;
use super::common::{detect_stderr, drow, drow_ok, load, repo, smoke};

fn shipped(name: &str) -> std::path::PathBuf {
    repo().join("models").join(format!("{name}.onnx"))
}

fn run(m: &mut DrowModel, input: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
    let (mut p, mut v) = (vec![0f32; n * 4], vec![0f32; n * 2]);
    m.infer(input, n, &mut p, &mut v).unwrap();
    (p, v)
}

fn close(x: &[f32], y: &[f32]) -> bool {
    // int8 models quantise activations with fixed scales: a beam's output does not depend on
    // which other beams share its batch.
    x.iter().zip(y).all(|(x, y)| (x - y).abs() <= 1e-5)
}

#[test]
fn screened_beams_keep_the_screens_outputs_and_the_others_the_networks() {
    let (main, screen) = (shipped("drow3-lf-t5-int8"), shipped("drow3-t1-int8"));
    let input = npy::read(&main.with_file_name("drow3-lf-t5-int8.parity-input.npy")).unwrap().to_f32();
    let mut m = load(&main).unwrap();
    let (t, s) = (m.meta().cutout.time_steps, m.meta().cutout.samples);
    let n = input.len() / (t * s);
    let (full_p, full_v) = run(&mut m, &input, n);
    // The screen on its own, on every beam's current scan (the last time step).
    let current: Vec<f32> = input.chunks_exact(t * s).flat_map(|beam| &beam[(t - 1) * s..]).copied().collect();
    let (screen_p, screen_v) = run(&mut load(&screen).unwrap(), &current, n);

    for (threshold, gate) in [(0.3f32, None), (0.3, Some(BeamGate { min_step_m: 0.1, max_width_m: 1.0, stride: 1 })), (0.0, None)] {
        let spec = ScreenSpec { model: screen.display().to_string(), min_foreground: threshold };
        m.set_gate(gate.clone()).unwrap();
        m.set_screen(Some(spec.clone())).unwrap();
        assert_eq!(m.screen().map(|(p, s)| (p.to_path_buf(), s.min_foreground)), Some((screen.clone(), threshold)));
        let before = m.gate_count();
        let (p, v) = run(&mut m, &input, n);
        let count = m.gate_count();
        let mut gated = Vec::new();
        match &gate {
            Some(g) => g.select(&input, &m.meta().cutout, &mut gated),
            None => gated.extend(0..n),
        }
        let kept: Vec<usize> = gated.iter().copied().filter(|&i| spec.passes(&screen_p[i * 4..i * 4 + 4])).collect();
        let label = format!("threshold {threshold}, gate {gate:?}");
        assert_eq!((count.beams - before.beams, count.screened - before.screened, count.evaluated - before.evaluated), (n as u64, gated.len() as u64, kept.len() as u64), "{label}: counted");
        for i in 0..n {
            let (a, b) = (&p[i * 4..i * 4 + 4], &v[i * 2..i * 2 + 2]);
            let (want_p, want_v) = if kept.contains(&i) {
                (&full_p[i * 4..i * 4 + 4], &full_v[i * 2..i * 2 + 2])
            } else if gated.contains(&i) {
                (&screen_p[i * 4..i * 4 + 4], &screen_v[i * 2..i * 2 + 2])
            } else {
                (&GATED_PROBS[..], &[0.0f32, 0.0][..])
            };
            assert!(close(a, want_p) && close(b, want_v), "{label}: beam {i}: {a:?} {b:?}, expected {want_p:?} {want_v:?}");
        }
        if threshold == 0.0 {
            assert_eq!(kept.len(), gated.len(), "threshold 0 passes every beam on");
        } else {
            assert!(!kept.is_empty() && kept.len() < gated.len(), "{label}: the parity scan has walls and objects ({} of {})", kept.len(), gated.len());
        }
    }
    m.set_screen(None).unwrap();
    m.set_gate(None).unwrap();
    assert!(m.screen().is_none());
    let (p, _) = run(&mut m, &input, n);
    assert!(close(&p, &full_p), "without a screen the network runs on every beam again");
}

#[test]
fn the_current_scan_of_a_temporal_cutout_is_the_single_scan_cutout() {
    // A driving robot, so the past scans are odometry-rotated: the current one never is.
    let sensor = SensorProfile::load("sick-s300").unwrap();
    let world = drow_sim::WorldConfig::load("care-home-aisle").unwrap();
    let mut sim = drow_sim::Simulator::new(&world, sensor.clone(), 3);
    let steps: Vec<_> = (0..8).map(|_| sim.step()).collect();
    let odom = Some(steps.iter().map(|f| f.odom).collect());
    let scans = steps.into_iter().map(|f| Scan { seq: f.seq, time: f.time, ranges: f.ranges }).collect();
    let seq = Sequence { name: "drive".into(), prefix: "drive".into(), sensor: sensor.clone(), scans, labels: Default::default(), odom };
    let t5 = load(&shipped("drow3-lf-t5-int8")).unwrap().meta().cutout.clone();
    let t1 = load(&shipped("drow3-t1-int8")).unwrap().meta().cutout.clone();
    ScreenSpec::check_cutouts(&t5, &t1).unwrap();
    let (mut b5, mut b1) = (CutoutBuilder::new(&t5, &sensor).unwrap(), CutoutBuilder::new(&t1, &sensor).unwrap());
    let (mut c5, mut c1) = (vec![0f32; b5.output_len()], vec![0f32; b1.output_len()]);
    let s = t5.samples;
    for row in [0, 4, 7] {
        b5.sequence_row_into(&seq, row, &mut c5).unwrap();
        b1.sequence_row_into(&seq, row, &mut c1).unwrap();
        let last: Vec<f32> = c5.chunks_exact(t5.time_steps * s).flat_map(|beam| &beam[(t5.time_steps - 1) * s..]).copied().collect();
        assert_eq!(last, c1, "row {row}");
    }
}

#[test]
fn a_screen_that_does_not_fit_is_refused_with_both_files_named() {
    let mut t1 = load(&shipped("drow3-t1-int8")).unwrap();
    let spec = |model: String| Some(ScreenSpec { model, min_foreground: 0.1 });
    let e = t1.set_screen(spec(shipped("drow3-lf-t5-int8").display().to_string())).unwrap_err().to_string();
    assert!(e.contains("drow3-t1-int8.onnx") && e.contains("drow3-lf-t5-int8.onnx") && e.contains("do not fit"), "{e}");
    let e = t1.set_screen(spec("/nonexistent/screen.onnx".into())).unwrap_err().to_string();
    assert!(e.contains("/nonexistent/screen.onnx") && e.contains("does not exist"), "{e}");
    assert!(t1.screen().is_none(), "a refused screen leaves none");
    let test = smoke().data.join("test");
    for (bad, why) in [("/nonexistent/screen.onnx,0.1", "does not exist"), ("drow3-t1-int8", "M.onnx,MIN_FG"), ("drow3-t1-int8,2", "min_foreground")] {
        let out = drow(&["detect", "--model", "drow3-t1-int8", "--data", test.to_str().unwrap(), "--out", "-", "--threads", "1", "--screen", bad]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && stderr.contains(why) && !stderr.contains("panicked"), "--screen {bad}: {stderr}");
    }
}

#[test]
fn tune_gate_writes_a_screen_that_detect_uses() {
    let s = smoke();
    let p = |p: &std::path::Path| p.to_str().unwrap().to_string();
    let (test, val) = (p(&s.data.join("test")), p(&s.data.join("val")));
    // Written beside the screen, so the metadata names it by its file name.
    let screened = s.int8.with_file_name("screened.onnx");
    // A smoke-trained model's AUCs mean little, so any loss is allowed: the threshold that
    // passes the fewest beams is chosen.
    let out = drow_ok(&["tune-gate", "--model", &p(&s.fp32), "--data", &val, "--screen", &p(&s.int8), "--min-foreground", "0.0,1.0", "--max-loss", "100", "--out", &p(&screened)]);
    assert!(out.contains("min foreground") && out.contains("its own time") && out.contains("chosen: screen") && out.contains("wrote"), "{out}");
    let model = load(&screened).unwrap();
    assert_eq!(model.meta().screen.as_ref().map(|s| s.model.as_str()), Some("drow3-t1-int8.onnx"));
    assert_eq!(model.screen().map(|(path, _)| path.to_path_buf()), Some(s.int8.clone()));
    assert!(model.meta().gate.is_none());
    let share = model.meta().metrics["gate_tuning"]["evaluated_share"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&share), "{share}");
    // Copied away from its screen, the model says which file it misses and who named it.
    let alone = s.dir.join("screened-alone.onnx");
    std::fs::copy(&screened, &alone).unwrap();
    let e = load(&alone).err().expect("its screen is not beside it").to_string();
    assert!(e.contains("drow3-t1-int8.onnx") && e.contains("metadata") && e.contains("does not exist"), "{e}");
    let detect = |screen: &str| detect_stderr(&screened, &test, &["--screen", screen]);
    assert!(detect("model").contains("the screen ran on 100.0%"), "the model's own screen");
    assert!(detect("off").contains("evaluated 100.0% of the beams") && !detect("off").contains("screen"));
}
