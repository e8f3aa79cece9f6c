//! `drow bench`: every row it prints is a real timing of the named model on this machine, and
//! its JSON says the same; a model that is not there is named.

use crate::common::*;

#[test]
fn drow_bench_times_the_named_models_and_names_the_cpu() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("bench.json");
    let out = drow_ok(&[
        "bench", "--models", "drow3-t1-int8,drow3-lf-t5-int8", "--threads", "1", "--frames", "2", "--warmup", "1", "--json",
        json.to_str().unwrap(),
    ]);
    assert!(out.contains("machine: ") && out.contains("cores"), "{out}");
    let table: Vec<&str> = out.lines().filter(|l| l.starts_with("drow3-")).collect();
    assert_eq!(table.len(), 2, "{out}");
    assert!(table[0].contains("int8") && table[1].split_whitespace().nth(2) == Some("5"), "T of the late-fusion model: {out}");
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = doc["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for r in rows {
        let (p50, hz) = (r["p50_ms"].as_f64().unwrap(), r["hz"].as_f64().unwrap());
        assert!(p50 > 0.0 && hz > 0.0 && r["frames"] == 2 && r["beams"] == 450, "{r}");
        let evaluated = r["beams_evaluated"].as_f64().unwrap();
        assert!((0.0..=450.0).contains(&evaluated), "{r}");
    }
    assert!(!doc["machine"]["cpu"].as_str().unwrap().is_empty());

    let err = drow_err(&["bench", "--models", "no-such-model", "--frames", "1"]);
    assert!(err.contains("no-such-model"), "{err}");
}
