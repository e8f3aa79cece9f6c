//! The beam gate (`drow_core::gate`) in the real runtime: the beams it passes get exactly the
//! network's outputs of an ungated run, the others certain background and no vote, on every
//! shipped model; `drow tune-gate` writes a gate that `drow detect` then uses.

use drow_core::gate::{BeamGate, GATED_PROBS};
use drow_io::npy;
use super::common::{detect_stderr, drow_ok, load, repo, smoke};

/// Ungated and gated runs of `model` on its parity input (real cutouts of every kind of beam).
fn compare(name: &str, gate: &BeamGate) -> (usize, usize) {
    let path = repo().join("models").join(format!("{name}.onnx"));
    let input = npy::read(&path.with_file_name(format!("{name}.parity-input.npy"))).unwrap().to_f32();
    let mut m = load(&path).unwrap_or_else(|e| panic!("{e}"));
    let cutout = m.meta().cutout.clone();
    let n = input.len() / (cutout.time_steps * cutout.samples);
    let run = |m: &mut drow_runtime::model::DrowModel| {
        let (mut p, mut v) = (vec![0f32; n * 4], vec![0f32; n * 2]);
        m.infer(&input, n, &mut p, &mut v).unwrap();
        (p, v)
    };
    m.set_gate(None).unwrap();
    let (probs, votes) = run(&mut m);
    m.set_gate(Some(gate.clone())).unwrap();
    let before = m.gate_count();
    let (gp, gv) = run(&mut m);
    let mut passed = Vec::new();
    gate.select(&input, &cutout, &mut passed);
    let count = m.gate_count();
    assert_eq!((count.beams - before.beams, count.evaluated - before.evaluated), (n as u64, passed.len() as u64), "{name}: counted");
    // int8 models quantise activations with fixed scales, so a beam's output does not depend
    // on which other beams share its batch either.
    let tolerance = 1e-5;
    for i in 0..n {
        let (a, b) = (&gp[i * 4..i * 4 + 4], &gv[i * 2..i * 2 + 2]);
        if passed.contains(&i) {
            let close = |x: &[f32], y: &[f32]| x.iter().zip(y).all(|(x, y)| (x - y).abs() <= tolerance);
            assert!(close(a, &probs[i * 4..i * 4 + 4]) && close(b, &votes[i * 2..i * 2 + 2]), "{name}: beam {i} passed the gate but its outputs changed");
        } else {
            assert_eq!((a, b), (&GATED_PROBS[..], &[0.0f32, 0.0][..]), "{name}: gated beam {i}");
        }
    }
    (passed.len(), n)
}

#[test]
fn gated_beams_are_background_and_the_others_keep_the_networks_outputs() {
    for name in ["drow3-t1", "drow3-t1-int8", "drow3-lf-t5", "drow3-lf-t5-int8"] {
        let (passed, n) = compare(name, &BeamGate { min_step_m: 0.1, max_width_m: 1.0, stride: 1 });
        assert!(passed > 0 && passed < n, "{name}: the parity scan has walls and objects, so some beams pass and some do not ({passed} of {n})");
        let (strided, _) = compare(name, &BeamGate { min_step_m: 0.1, max_width_m: 1.0, stride: 2 });
        assert!(strided <= passed.div_ceil(2) + 1 && strided > 0, "{name}: stride 2 keeps about every other passed beam ({strided} of {passed})");
        let (none, _) = compare(name, &BeamGate { min_step_m: 2.0, max_width_m: 0.01, stride: 1 });
        assert_eq!(none, 0, "{name}: no surface is narrower than 1 cm");
    }
}

#[test]
fn tune_gate_writes_a_gate_that_detect_uses() {
    let s = smoke();
    let p = |p: &std::path::Path| p.to_str().unwrap().to_string();
    let (test, val) = (p(&s.data.join("test")), p(&s.data.join("val")));
    let gated = s.dir.join("gated.onnx");
    // A smoke-trained model's AUCs mean little, so any loss is allowed: the largest step and
    // the narrowest width are chosen.
    let out = drow_ok(&[
        "tune-gate", "--model", &p(&s.fp32), "--data", &val, "--steps", "0.1,0.3", "--widths", "0.6,1.0", "--strides", "1", "--max-loss", "100", "--out",
        &p(&gated),
    ]);
    assert!(out.contains("of the beams vote") && out.contains("chosen: stride 1, step 0.3 m, width 0.6 m") && out.contains("wrote"), "{out}");
    let model = load(&gated).unwrap();
    assert_eq!(model.gate(), Some(&BeamGate { min_step_m: 0.3, max_width_m: 0.6, stride: 1 }));
    let tuning = &model.meta().metrics["gate_tuning"];
    let share = tuning["evaluated_share"].as_f64().unwrap();
    assert!(share > 0.0 && share < 1.0, "{tuning}");
    let detect = |gate: &str| detect_stderr(&gated, &test, &["--gate", gate]);
    let own = detect("model");
    assert!(!own.contains("evaluated 100.0% of the beams"), "the model's own gate: {own}");
    assert!(detect("off").contains("evaluated 100.0% of the beams"));
    for (bad, why) in [("0.1", "STEP_M,WIDTH_M"), ("0.1,-1", "max_width_m")] {
        let out = super::common::drow(&["detect", "--model", &p(&gated), "--data", &test, "--out", "-", "--gate", bad]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && stderr.contains(why) && !stderr.contains("panicked"), "--gate {bad}: {stderr}");
    }
}
