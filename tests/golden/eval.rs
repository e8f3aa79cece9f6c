//! Golden: evaluation (see ../shared/golden/README.md, "Evaluation" and "Evaluation,
//! harder case").

use crate::common::{golden_dir, leigh_dir};
use drow_core::dataset::Sequence;
use drow_core::eval::{pr_curve, Label, PrCurve, Scored};
use drow_core::geometry::rphi_to_xy;
use serde_json::Value;
use std::path::Path;

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

/// Compares a curve and its metrics with the golden block. `stored` is how the reference
/// stored its arrays: its curves take the dtype of the scores, so float32 scores give
/// float32-rounded recall and precision (and a float32 AUC); float64 scores, float64.
fn assert_curve(name: &str, ours: &PrCurve, golden: &Value, stored: fn(f64) -> f64, metric_tol: f64) {
    for key in ["threshold", "recall", "precision"] {
        let want = floats(&golden[key]);
        let got = match key {
            "threshold" => &ours.threshold,
            "recall" => &ours.recall,
            _ => &ours.precision,
        };
        assert_eq!(got.len(), want.len(), "{name} {key}: length");
        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
            assert!((stored(*g) - w).abs() <= 1e-9, "{name} {key}[{i}]: {g} vs golden {w}");
        }
    }
    let m = ours.metrics();
    for (key, got) in [("auc", m.auc), ("peak_f1", m.peak_f1), ("eer", m.eer)] {
        let want = golden[key].as_f64().unwrap();
        let got = got.unwrap_or_else(|| panic!("{name}: {key} undefined"));
        assert!((got - want).abs() <= metric_tol, "{name} {key}: {got} vs golden {want} (diff {:e})", got - want);
    }
}

#[test]
fn synthetic_eval_matches_reference() {
    let Some(dir) = golden_dir("synthetic_eval_matches_reference") else { return };
    let g = read_json(&dir.join("eval_synthetic.json"));
    let labels: Vec<Label> = g["gt"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| Label { x: l[0].as_f64().unwrap(), y: l[1].as_f64().unwrap(), frame: l[2].as_u64().unwrap() as usize })
        .collect();
    let dets: Vec<Scored> = g["detections"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| Scored {
            x: d[0].as_f64().unwrap(),
            y: d[1].as_f64().unwrap(),
            score: d[2].as_f64().unwrap(),
            frame: d[3].as_u64().unwrap() as usize,
        })
        .collect();
    for radius in ["0.5", "0.3"] {
        let curve = pr_curve(&dets, &labels, radius.parse().unwrap());
        assert_curve(&format!("synthetic r={radius}"), &curve, &g[radius], |v| v, 1e-9);
    }
}

#[test]
fn leigh_person_eval_matches_reference() {
    let Some(dir) = golden_dir("leigh_person_eval_matches_reference") else { return };
    let Some(leigh) = leigh_dir("leigh_person_eval_matches_reference") else { return };
    let seq = Sequence::load(leigh.join("leigh_pos1"), None).unwrap();
    let voting = read_json(&dir.join("leigh_pos1_voting.json"));
    let golden = read_json(&dir.join("leigh_pos1_eval_person.json"));
    let mut labels = Vec::new();
    let mut dets = Vec::new();
    for (frame, (row, frame_dets)) in voting["frames"].as_array().unwrap().iter().zip(voting["detections"].as_array().unwrap()).enumerate() {
        let persons = &seq.labels_at(row.as_u64().unwrap() as usize).expect("a labelled frame").persons;
        labels.extend(persons.iter().map(|&(r, phi)| {
            let (x, y) = rphi_to_xy(r, phi);
            Label { frame, x, y }
        }));
        dets.extend(frame_dets.as_array().unwrap().iter().map(|d| Scored {
            frame,
            x: d[0].as_f64().unwrap(),
            y: d[1].as_f64().unwrap(),
            score: d[2][3].as_f64().unwrap(),
        }));
    }
    for radius in ["0.5", "0.3"] {
        let g = &golden[radius];
        assert_eq!(labels.len() as u64, g["n_gt"].as_u64().unwrap());
        assert_eq!(dets.len() as u64, g["n_dets"].as_u64().unwrap());
        let curve = pr_curve(&dets, &labels, radius.parse().unwrap());
        // The reference integrated its float32 curve in float32: its AUC is off the float64
        // one by float32 rounding (3e-8 here, about half a float32 step at 0.96); peak-F1
        // and EER are exactly 1.
        assert_curve(&format!("leigh person r={radius}"), &curve, g, |v| v as f32 as f64, 1e-7);
    }
}
