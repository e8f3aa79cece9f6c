//! `drow eval` on the real recording `leigh_pos1`, with detections made from its labels.

use crate::common::{drow, drow_ok, leigh_dir};
use drow_core::dataset::Sequence;
use drow_core::detections::{write_jsonl, Detection};
use drow_core::geometry::rphi_to_xy;
use std::path::Path;

/// One detection per person label; `perturb(k, x, y)` may move or drop the k-th.
fn detections_from_labels(seq: &Sequence, perturb: impl Fn(usize, f64, f64) -> Option<(f64, f64)>) -> Vec<Detection> {
    let labels = seq.labels.iter().flat_map(|(&frame, l)| l.persons.iter().map(move |&p| (frame, p)));
    labels
        .enumerate()
        .filter_map(|(k, (frame, (r, phi)))| {
            let (x, y) = rphi_to_xy(r, phi);
            let (x, y) = perturb(k, x, y)?;
            // Varied scores, so that the ranking is not just the input order.
            let p = 0.6 + 0.3 * ((k * 7919) % 100) as f64 / 100.0;
            Some(Detection { sequence: seq.name.clone(), seq: frame, x, y, probs: [1.0 - p, 0.0, 0.02, p - 0.02], votes: None })
        })
        .collect()
}

fn write(path: &Path, dets: &[Detection]) {
    let mut buf = Vec::new();
    write_jsonl(&mut buf, dets).unwrap();
    std::fs::write(path, buf).unwrap();
}

/// The table's `(AUC, peak-F1, EER)` cells of `class` in the block of `radius`.
fn row<'a>(table: &'a str, radius: &str, class: &str) -> Vec<&'a str> {
    let block = table.split("radius ").find(|b| b.starts_with(&format!("{radius} m"))).unwrap_or_else(|| panic!("no radius {radius}:\n{table}"));
    let line = block.lines().find(|l| l.starts_with(class)).unwrap_or_else(|| panic!("no {class} row:\n{table}"));
    line.split_whitespace().skip(2).collect()
}

#[test]
fn perfect_and_perturbed_detections_on_leigh_pos1() {
    let Some(leigh) = leigh_dir("perfect_and_perturbed_detections_on_leigh_pos1") else { return };
    let prefix = leigh.join("leigh_pos1");
    let seq = Sequence::load(&prefix, None).unwrap();
    let n = seq.labels.values().map(|l| l.persons.len()).sum::<usize>();
    let dir = tempfile::tempdir().unwrap();
    let data = prefix.to_str().unwrap();

    // Perfect: every label found. The reference AUC integrates from recall 1/n, so (n-1)/n.
    let perfect = dir.path().join("perfect.jsonl");
    write(&perfect, &detections_from_labels(&seq, |_, x, y| Some((x, y))));
    let (png, csv, json) = (dir.path().join("pr.png"), dir.path().join("pr.csv"), dir.path().join("pr.json"));
    let out = drow_ok(&[
        "eval", "--data", data, "--detections", perfect.to_str().unwrap(), "--plot", png.to_str().unwrap(),
        "--curves", csv.to_str().unwrap(), "--json", json.to_str().unwrap(),
    ]);
    let auc = format!("{:.1}", 100.0 * (n - 1) as f64 / n as f64);
    assert_eq!(row(&out, "0.5", "person"), vec![auc.as_str(), "100.0", "100.0"], "{out}");
    assert_eq!(row(&out, "0.5", "agnostic"), vec![auc.as_str(), "100.0", "100.0"], "{out}");
    assert_eq!(row(&out, "0.5", "wheelchair"), vec!["-", "-", "-"], "no wheelchair labels: {out}");
    assert!(out.starts_with(&format!("{} labelled frames, {n} detections scored", seq.labels.len())), "{out}");
    assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");
    let curves = std::fs::read_to_string(&csv).unwrap();
    assert!(curves.starts_with("radius,class,rank,threshold,recall,precision\n"));
    assert_eq!(curves.lines().count(), 1 + 2 * n, "person and agnostic curves, one row per detection");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(summary["results"][0]["classes"]["person"]["peak_f1"], 1.0);
    assert_eq!(summary["results"][0]["classes"]["person"]["labels"], n);

    // Perturbed: every 4th moved 0.4 m (a hit at 0.5 m, a miss at 0.3 m), every 10th
    // dropped, plus a confident false positive 3 m off in every 5th frame.
    let mut dets = detections_from_labels(&seq, |k, x, y| match k {
        _ if k % 10 == 9 => None,
        _ if k % 4 == 0 => Some((x + 0.4, y)),
        _ => Some((x, y)),
    });
    let fps: Vec<Detection> =
        dets.iter().step_by(5).map(|d| Detection { x: d.x + 3.0, probs: [0.02, 0.0, 0.0, 0.98], ..d.clone() }).collect();
    dets.extend(fps.iter().cloned());
    let perturbed = dir.path().join("perturbed.jsonl");
    write(&perturbed, &dets);
    let out = drow_ok(&["eval", "--data", data, "--detections", perturbed.to_str().unwrap(), "--radius", "0.5", "--radius", "0.3"]);
    let cell = |radius, class, i: usize| -> f64 { row(&out, radius, class)[i].parse().unwrap() };
    let (auc_05, auc_03) = (cell("0.5", "person", 0), cell("0.3", "person", 0));
    assert!(auc_03 < auc_05 && auc_05 < 90.0 && auc_03 > 20.0, "AUC {auc_05} at 0.5 m, {auc_03} at 0.3 m:\n{out}");
    assert!(cell("0.5", "person", 1) < 100.0 && cell("0.3", "person", 1) < cell("0.5", "person", 1), "{out}");

    // --hot-spots: at 0.5 m the confident false positives are the only ones, all above the
    // operating point, and the cells account for each of them once.
    let spots_json = dir.path().join("spots.json");
    let out_spots = drow_ok(&[
        "eval", "--data", data, "--detections", perturbed.to_str().unwrap(), "--hot-spots", "0.5", "--json", spots_json.to_str().unwrap(),
    ]);
    let line = format!(", {} accepted, {} false positives in ", dets.len(), fps.len());
    assert!(out_spots.lines().any(|l| l.starts_with("radius 0.5 m, person: threshold ") && l.contains(&line)), "{out_spots}");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&spots_json).unwrap()).unwrap();
    let person = summary["hot_spots"]["scopes"].as_array().unwrap().iter().find(|h| h["class"] == "person").unwrap();
    let cells = person["cells"].as_array().unwrap();
    assert_eq!(cells.iter().map(|c| c["false_positives"].as_u64().unwrap()).sum::<u64>(), fps.len() as u64);
    assert!(cells.windows(2).all(|w| w[0]["false_positives"].as_u64() >= w[1]["false_positives"].as_u64()), "fullest first");
    let bad = drow(&["eval", "--data", data, "--detections", perturbed.to_str().unwrap(), "--hot-spots", "-1"]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("cell size -1"));

    // The false positives lie off to the right of the labelled region: --region leaves them out.
    let inside = |x: f64, y: f64| (-2.0..=2.0).contains(&x) && (0.0..=8.0).contains(&y);
    let labels_out = seq.labels.values().flat_map(|l| &l.persons).map(|&(r, phi)| rphi_to_xy(r, phi)).filter(|&(x, y)| !inside(x, y)).count();
    let dets_out = dets.iter().filter(|d| !inside(d.x, d.y)).count();
    assert!(dets_out >= dets.len() / 6, "{dets_out} of {} detections outside", dets.len());
    let out_region = drow_ok(&["eval", "--data", data, "--detections", perturbed.to_str().unwrap(), "--region", "-2,2,0,8"]);
    let note = format!("left out {labels_out} labels and {dets_out} detections outside it");
    assert!(out_region.starts_with("region x [-2.0, 2.0] y [0.0, 8.0] m: ") && out_region.contains(&note), "{out_region}");
    let auc_region: f64 = row(&out_region, "0.5", "person")[0].parse().unwrap();
    assert!(auc_region > auc_05 + 5.0, "AUC {auc_region} in the region, {auc_05} on the whole scan");
    let bad = drow(&["eval", "--data", data, "--detections", perturbed.to_str().unwrap(), "--region", "2,-2,0,8"]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("region '2,-2,0,8'"));
}

/// `--unlabelled-movers` on `leigh_pos3`, whose labels name one person while a second walks
/// away at the far edge of the labelled region (rows 216-230, about 5.3-6.0 m ahead, slightly
/// right; the positions are where `drow adapt`'s tracker followed them): confident detections
/// on that person are left out, the same on the wall 1 m ahead still count.
#[test]
fn unlabelled_movers_are_left_out_and_the_wall_is_not() {
    let Some(leigh) = leigh_dir("unlabelled_movers_are_left_out_and_the_wall_is_not") else { return };
    let prefix = leigh.join("leigh_pos3");
    let seq = Sequence::load(&prefix, None).unwrap();
    let walker = [(216, 5.323, -0.1882), (218, 5.418, -0.2032), (220, 5.511, -0.2094), (222, 5.614, -0.2103), (224, 5.660, -0.2177), (226, 5.746, -0.2320), (228, 5.822, -0.2341), (230, 5.955, -0.2243)];
    let mut dets = detections_from_labels(&seq, |_, x, y| Some((x, y)));
    for &(frame, r, phi) in &walker {
        assert!(seq.labels.contains_key(&frame), "row {frame} is labelled");
        let (x, y) = rphi_to_xy(r, phi);
        for (x, y) in [(x, y), (-1.0, 0.95)] {
            dets.push(Detection { sequence: seq.name.clone(), seq: frame, x, y, probs: [0.01, 0.0, 0.0, 0.99], votes: None });
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("dets.jsonl");
    write(&path, &dets);
    let data = prefix.to_str().unwrap();
    let strict = drow_ok(&["eval", "--data", data, "--detections", path.to_str().unwrap()]);
    let movers = drow_ok(&["eval", "--data", data, "--detections", path.to_str().unwrap(), "--unlabelled-movers"]);
    assert!(movers.starts_with(&format!("unlabelled movers: left out {} detections farther than 1 m from every label", walker.len())), "{movers}");
    let auc = |out: &str| -> f64 { row(out, "0.5", "person")[0].parse().unwrap() };
    assert!(auc(&movers) > auc(&strict) && auc(&movers) < 99.0, "the wall's false positives still count: {movers}\n{strict}");
    let conflict = drow(&["eval", "--data", data, "--tracks", path.to_str().unwrap(), "--unlabelled-movers"]);
    assert!(!conflict.status.success(), "--unlabelled-movers scores detections, not tracks");
}

#[test]
fn bad_detections_fail_with_one_line() {
    let Some(leigh) = leigh_dir("bad_detections_fail_with_one_line") else { return };
    let data = leigh.join("leigh_pos1");
    let dir = tempfile::tempdir().unwrap();
    let unknown = dir.path().join("unknown.jsonl");
    std::fs::write(&unknown, "{\"sequence\":\"elsewhere\",\"seq\":2,\"x\":0,\"y\":1,\"probs\":[0,0,0,1]}\n").unwrap();
    let malformed = dir.path().join("malformed.jsonl");
    std::fs::write(&malformed, "{\"sequence\":\"leigh_pos1\",\"seq\":2,\"x\":0,\"y\":1,\"probs\":[0,0,0,1]}\n{\"x\":\n").unwrap();
    for (file, expect) in [(&unknown, "'elsewhere', which is not among the data"), (&malformed, "malformed.jsonl:2")] {
        let out = drow(&["eval", "--data", data.to_str().unwrap(), "--detections", file.to_str().unwrap()]);
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        let err_line = err.lines().find(|l| l.starts_with("drow: error:")).unwrap_or_else(|| panic!("{err}"));
        assert!(err_line.contains(expect), "{err}");
    }
}

#[test]
fn write_thresholds_stores_each_class_peak_f1_threshold_in_the_model() {
    use drow_core::dataset::{load_sequences, Class};
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("val");
    drow_ok(&["sim", "--out", data.to_str().unwrap(), "--sequences", "2", "--frames", "100", "--seed", "6", "--label-every", "2"]);
    let seqs = load_sequences(&[data.clone()], None).unwrap();
    // Per label a detection of its class with a score that falls with the label's index, and
    // after every third label a false one of the same class 3 m away scoring in between: the
    // peak F1 of each class sits at a score the test knows only through drow eval's curve.
    let mut dets = Vec::new();
    for seq in &seqs {
        let mut k = 0usize;
        for (&frame, labels) in &seq.labels {
            for (class, (r, phi)) in labels.iter() {
                let (x, y) = rphi_to_xy(r, phi);
                let p = 0.95 - 0.5 * ((k * 37) % 100) as f64 / 100.0;
                let mut probs = [1.0 - p, 0.0, 0.0, 0.0];
                probs[class.index()] = p;
                dets.push(Detection { sequence: seq.name.clone(), seq: frame, x, y, probs, votes: None });
                if k % 3 == 0 {
                    let mut probs = [0.4, 0.0, 0.0, 0.0];
                    probs[class.index()] = 0.6;
                    dets.push(Detection { sequence: seq.name.clone(), seq: frame, x: x + 3.0, y, probs, votes: None });
                }
                k += 1;
            }
        }
    }
    let dets_path = dir.path().join("dets.jsonl");
    write(&dets_path, &dets);
    let model = dir.path().join("m.onnx");
    std::fs::copy(concat!(env!("CARGO_MANIFEST_DIR"), "/models/drow3-t1-int8.onnx"), &model).unwrap();
    let before = drow_io::onnx_props::read_model_meta(&model).unwrap();
    let out = drow_ok(&["eval", "--data", data.to_str().unwrap(), "--detections", dets_path.to_str().unwrap(), "--write-thresholds", model.to_str().unwrap()]);
    let meta = drow_io::onnx_props::read_model_meta(&model).unwrap();
    let t = meta.thresholds.expect("thresholds written");
    assert_eq!(t.chosen_by, "peak-F1 at 0.5 m");
    assert!(t.chosen_on.contains(&seqs[0].name), "{t:?}");
    for class in Class::FOREGROUND {
        let line = out.lines().find(|l| l.starts_with(&format!("operating threshold {}", class.name()))).unwrap_or_else(|| panic!("{out}"));
        let printed: f64 = line.split_whitespace().nth(3).unwrap().parse().unwrap();
        assert!((t.of(class) - printed).abs() < 5e-4, "{class:?}: {line} vs {t:?}");
        assert!((0.45..=0.95).contains(&t.of(class)), "a detection score of the class: {t:?}");
    }
    assert_eq!(meta.voting, before.voting, "everything else is kept");
    assert_eq!(meta.cutout, before.cutout);

    // A recording without wheelchair labels has no wheelchair threshold: an error naming it,
    // and the model is left as it was.
    let Some(leigh) = leigh_dir("write_thresholds_stores_each_class_peak_f1_threshold_in_the_model") else { return };
    let prefix = leigh.join("leigh_pos1");
    let seq = Sequence::load(&prefix, None).unwrap();
    write(&dets_path, &detections_from_labels(&seq, |_, x, y| Some((x, y))));
    let out = drow(&["eval", "--data", prefix.to_str().unwrap(), "--detections", dets_path.to_str().unwrap(), "--write-thresholds", model.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("no wheelchair labels"), "{err}");
    assert_eq!(drow_io::onnx_props::read_model_meta(&model).unwrap().thresholds, Some(t));
}
