//! The training pipeline in miniature, end to end through the real components: `drow sim`
//! -> `drow dataset export` -> `train.py --smoke` -> the exported models match PyTorch in
//! the Rust runtime -> `drow detect` -> `drow eval` -> `drow tune-voting` writes a model that
//! loads with the tuned parameters.

use drow_core::model::METADATA_KEY;
use drow_io::onnx_props::read_metadata;
use super::common::{drow_ok, load, smoke};
use super::parity::check_parity;

#[test]
fn smoke_trained_model_detects_scores_and_tunes() {
    let s = smoke();
    let p = |p: &std::path::Path| p.to_str().unwrap().to_string();
    for model in [&s.fp32, &s.int8] {
        check_parity(model);
    }
    assert_eq!(load(&s.int8).unwrap().meta().quantization.as_deref(), Some("int8-qdq"));

    let (test, val) = (p(&s.data.join("test")), p(&s.data.join("val")));
    let dets = s.dir.join("dets.jsonl");
    drow_ok(&["detect", "--model", &p(&s.fp32), "--data", &test, "--out", &p(&dets), "--threads", "1"]);
    let lines = std::fs::read_to_string(&dets).unwrap();
    assert!(!lines.trim().is_empty(), "a model trained a few steps still votes somewhere");
    let json = s.dir.join("eval.json");
    let table = drow_ok(&["eval", "--data", &test, "--detections", &p(&dets), "--radius", "0.5", "--radius", "0.3", "--json", &p(&json)]);
    assert!(table.contains("radius 0.3 m") && table.contains("agnostic"), "{table}");
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(report["labelled_frames"], 40, "every frame of the test sequence is labelled");
    assert_eq!(report["results"].as_array().unwrap().len(), 2);
    assert!(report["results"][0]["classes"]["agnostic"]["labels"].as_u64().unwrap() > 0);

    let tuned = s.dir.join("tuned.onnx");
    let out = drow_ok(&["tune-voting", "--model", &p(&s.fp32), "--data", &val, "--trials", "8", "--seed", "2", "--out", &p(&tuned)]);
    assert!(out.contains("before:") && out.contains("after:") && out.contains("wrote"), "{out}");
    let line = out.lines().find(|l| l.starts_with("tuned voting parameters: ")).expect("params printed");
    let printed = drow_core::voting::VotingParams::from_json(line.trim_start_matches("tuned voting parameters: "), "stdout").unwrap();
    let model = load(&tuned).unwrap();
    assert_eq!(model.meta().voting, printed, "the written model carries the printed parameters");
    let tuning = &model.meta().metrics["voting_tuning"];
    assert_eq!((tuning["trials"].as_u64(), tuning["seed"].as_u64()), (Some(8), Some(2)));
    assert!(tuning["after"]["sum"].as_f64().unwrap() >= tuning["before"]["sum"].as_f64().unwrap());
    assert_eq!(tuning["objective"], "per-class+agnostic", "the default objective counts the agnostic AUC");
    let agnostic = tuning["after"]["agnostic"].as_f64().expect("the agnostic AUC is recorded");
    let per_class: f64 = ["wheelchair", "walker", "person"].iter().filter_map(|c| tuning["after"][c].as_f64()).sum();
    assert!((tuning["after"]["sum"].as_f64().unwrap() - per_class - agnostic).abs() < 1e-9, "{tuning}");
    if model.meta().voting != load(&s.fp32).unwrap().meta().voting {
        let largest = model.meta().voting.class_weights.iter().copied().fold(0.0, f64::max);
        assert!((largest - 1.0).abs() < 1e-12, "searched class weights have a largest of 1: {:?}", model.meta().voting.class_weights);
    }
    // Everything but the voting (and its record) is the original's.
    let meta = |path| -> serde_json::Value {
        let text = read_metadata(path).unwrap().into_iter().find(|(k, _)| k == METADATA_KEY).unwrap().1;
        serde_json::from_str(&text).unwrap()
    };
    let (mut a, mut b) = (meta(&s.fp32), meta(&tuned));
    for m in [&mut a, &mut b] {
        m.as_object_mut().unwrap().remove("voting");
        m["metrics"].as_object_mut().unwrap().remove("voting_tuning");
    }
    assert_eq!(a, b);
    check_parity_of_copy(&tuned, &s.fp32);
    drow_ok(&["detect", "--model", &p(&tuned), "--data", &test, "--out", &p(&s.dir.join("tuned.jsonl")), "--threads", "1"]);
}

/// The tuned file has no parity files of its own: its network must equal the original's.
fn check_parity_of_copy(tuned: &std::path::Path, original: &std::path::Path) {
    let input = drow_io::npy::read(original.with_file_name("drow3-t1.parity-input.npy")).unwrap();
    let n = input.shape[0];
    let run = |path| {
        let mut m = load(path).unwrap();
        let (mut probs, mut votes) = (vec![0f32; n * 4], vec![0f32; n * 2]);
        m.infer(&input.to_f32(), n, &mut probs, &mut votes).unwrap();
        (probs, votes)
    };
    assert_eq!(run(tuned), run(original), "rewriting the metadata left the network unchanged");
}
