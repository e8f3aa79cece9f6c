//! `drow adapt` in miniature: a short simulated recording of a world the model never saw, a few
//! fine-tuning steps, and the adapted model scores that world's scenery lower than the shipped
//! one did; bad recordings and models are refused by name.

use super::common::{drow_err, drow_ok, load, python};
use std::path::Path;

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// One simulated sequence of `frames` scans of a new world (a seed no training run used).
fn site(dir: &Path, frames: usize) -> std::path::PathBuf {
    let out = dir.join("site");
    drow_ok(&["sim", "--out", &s(&out), "--sequences", "1", "--frames", &frames.to_string(), "--world", "office", "--seed", "77"]);
    out
}

#[test]
fn adapting_to_a_new_world_lowers_the_score_of_its_scenery() {
    let dir = tempfile::tempdir().unwrap();
    let site = site(dir.path(), 200);
    let out = dir.path().join("adapted");
    let py = s(&python());
    drow_ok(&[
        "adapt", "--model", "drow3-t1", "--recordings", &s(&site), "--out", &s(&out), "--steps", "20", "--batch", "64",
        "--sim-frames", "100", "--threads", "2", "--python", &py,
    ]);
    let result: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("adaptation-result.json")).unwrap()).unwrap();
    let scenery = &result["scenery_foreground"][0];
    let (before, after) = (scenery["before"].as_f64().unwrap(), scenery["after"].as_f64().unwrap());
    assert!(before > 0.0 && after < before, "foreground on the site's scenery {before} -> {after}");
    // The adapted models carry what was done; the int8 one loads as well.
    let adapted = load(&out.join("drow3-t1-adapted.onnx")).unwrap();
    let record = adapted.meta().adaptation.as_ref().expect("the adaptation is in the metadata");
    assert_eq!(record["source"], "drow3-t1");
    let mined = &record["recordings"][0];
    assert!(mined["scenery_beams"].as_u64().unwrap() > 0 && mined["labelled_frames"].as_u64().unwrap() == 100, "{mined}");
    assert!(load(&out.join("drow3-t1-adapted-int8.onnx")).unwrap().meta().adaptation.is_some());
    let card = std::fs::read_to_string(out.join("drow3-t1-adapted.card.md")).unwrap();
    assert!(card.contains("`drow3-t1` adapted to a site") && card.contains("office_s77_000_sick-s300"), "{card}");
    // A second model of the same site from the pseudo-labels written (here the same model).
    let again = dir.path().join("again");
    drow_ok(&[
        "adapt", "--model", "drow3-t1", "--reuse-pseudo-labels", &s(&out.join("pseudo-labels")), "--sim", &s(&out.join("sim")),
        "--out", &s(&again), "--steps", "2", "--batch", "32", "--threads", "2", "--python", &py, "--name", "again", "--hard-negatives", "0.5",
        "--hard-negative-score", "0.05", "--hard-negative-copies", "3",
    ]);
    let reused = load(&again.join("again.onnx")).unwrap();
    let record = reused.meta().adaptation.clone().unwrap();
    assert!(record["mining_model"].as_str().unwrap().starts_with("the pseudo-labels in"), "{record}");
    assert_eq!(record["recordings"][0]["person_labels"], mined["person_labels"]);
    // Half the drawn background came first from the scenery beams the model scored 0.05 or more
    // (the office's chair and table legs), then from leg-sized blobs (the exporter's unit tests
    // check the order).
    let scored = record["recordings"][0]["scored_hard_beams"].as_u64().unwrap();
    assert!(scored > 0 && record["hard_negatives"].as_u64().unwrap() > 0 && record["hard_negative_score"] == 0.05, "{record}");
    // Each of those scored beams drawn was written three times (counted by the exporter's unit test).
    assert_eq!(record["hard_negative_copies"], 3, "{record}");
    let card = std::fs::read_to_string(again.join("again.card.md")).unwrap();
    assert!(card.contains("0.05 or more as foreground (each written 3 times), then leg-sized blobs"), "{card}");
    // Hand labels alone (`--labelled`, the recording's own labels read): no pseudo-labels, and
    // the card says so instead of an empty table of recordings.
    let hand = dir.path().join("hand");
    drow_ok(&[
        "adapt", "--model", "drow3-t1", "--labelled", &s(&site), "--sim", &s(&out.join("sim")), "--out", &s(&hand),
        "--steps", "2", "--batch", "32", "--threads", "2", "--python", &py, "--name", "hand",
    ]);
    let record = load(&hand.join("hand.onnx")).unwrap().meta().adaptation.clone().unwrap();
    assert!(record["recordings"].as_array().unwrap().is_empty(), "{record}");
    assert!(record["labelled"][0].as_str().unwrap().contains("office_s77_000_sick-s300"), "{record}");
    let card = std::fs::read_to_string(hand.join("hand.card.md")).unwrap();
    assert!(card.contains("No unlabelled recordings") && !card.contains("| recording |") && !card.contains("mining"), "{card}");
    // The recording is untouched (its labels were never read, nothing was written beside it).
    let mut files: Vec<String> = std::fs::read_dir(&site).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    files.sort();
    assert_eq!(files.len(), 8, "{files:?}");
}

#[test]
fn bad_inputs_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let short = site(dir.path(), 60);
    let out = s(&dir.path().join("o"));
    let e = drow_err(&["adapt", "--model", "drow3-t1", "--recordings", &s(&short), "--out", &out, "--sim-frames", "20"]);
    assert!(e.contains("office_s77_000_sick-s300: 60 scans over") && e.contains("at least 10 s"), "{e}");
    let e = drow_err(&["adapt", "--model", "drow3-t1-int8", "--recordings", &s(&short), "--out", &out]);
    assert!(e.contains("int8-qdq model has no trainable weights") && e.contains("drow3-t1.onnx"), "{e}");
    let e = drow_err(&["adapt", "--model", "drow3-t1", "--recordings", "/nonexistent/rec", "--out", &out]);
    assert!(e.contains("/nonexistent/rec"), "{e}");
    let e = drow_err(&["adapt", "--model", "drow3-t1", "--recordings", &s(&short), "--out", &out, "--hard-negatives", "1.5"]);
    assert!(e.contains("--hard-negatives 1.5"), "{e}");
    let e = drow_err(&["adapt", "--model", "drow3-t1", "--recordings", &s(&short), "--out", &out, "--hard-negative-score", "0.3"]);
    assert!(e.contains("--hard-negative-score 0.3") && e.contains("--hard-negatives"), "{e}");
    let e = drow_err(&["adapt", "--model", "drow3-t1", "--recordings", &s(&short), "--out", &out, "--hard-negatives", "0.5", "--hard-negative-score", "2"]);
    assert!(e.contains("--hard-negative-score 2: a probability"), "{e}");
    let e = drow_err(&["adapt", "--model", "drow3-t1", "--recordings", &s(&short), "--out", &out, "--hard-negatives", "0.5", "--hard-negative-copies", "4"]);
    assert!(e.contains("--hard-negative-copies 4") && e.contains("--hard-negative-score"), "{e}");
    let e = drow_err(&["adapt", "--model", "drow3-t1", "--recordings", &s(&short), "--out", &out, "--hard-negatives", "0.5", "--hard-negative-score", "0.3", "--hard-negative-copies", "0"]);
    assert!(e.contains("copies of each given hard negative: at least 1"), "{e}");
}
