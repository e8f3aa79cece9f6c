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

/// `DROW_CPU_LEVEL=x86-64-v3` (or `--cpu-level x86-64-v3`): the kernels of an AVX2 CPU without
/// VNNI (how the README's rows for such CPUs are measured); the machine line says which
/// features ONNX Runtime saw and that the rest was hidden, and a level that is no level is one
/// clear error on every CPU.
#[test]
fn drow_bench_under_a_hidden_cpu_level_names_it_and_sees_avx2_only() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("bench.json");
    // `drow bench` on drow3-t1-int8 with the level given by `DROW_CPU_LEVEL` or by the flag.
    let run = |env_level: Option<&str>, flag_level: Option<&str>| {
        let mut cmd = std::process::Command::new(bin("drow"));
        cmd.args(["bench", "--models", "drow3-t1-int8", "--threads", "1", "--frames", "2", "--warmup", "1", "--json", json.to_str().unwrap()]);
        match env_level {
            Some(level) => cmd.env("DROW_CPU_LEVEL", level),
            None => cmd.env_remove("DROW_CPU_LEVEL"),
        };
        if let Some(level) = flag_level {
            cmd.args(["--cpu-level", level]);
        }
        cmd.output().expect("drow binary runs")
    };
    let out = run(Some("avx2"), None);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("drow: error: DROW_CPU_LEVEL=\"avx2\"") && stderr.contains("x86-64-v3"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let flagged = run(None, Some("avx2"));
    let stderr = String::from_utf8_lossy(&flagged.stderr);
    assert!(flagged.status.code() == Some(2) && stderr.contains("expected x86-64-v3"), "{stderr}");

    if let Err(e) = drow_runtime::cpu_level::cpuid_faulting() {
        eprintln!("SKIPPED drow bench under DROW_CPU_LEVEL=x86-64-v3: {e}");
        return;
    }
    // The flag sets the variable for the command (and the services it would start).
    let out = run(None, Some("x86-64-v3"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}\n{stdout}", String::from_utf8_lossy(&out.stderr));
    let machine = stdout.lines().find(|l| l.starts_with("machine: ")).unwrap_or_else(|| panic!("{stdout}"));
    assert!(machine.contains("DROW_CPU_LEVEL=x86-64-v3") && !machine.contains("avx512") && !machine.contains("vnni"), "{machine}");
    // ONNX Runtime read CPUID through the handler, at start-up only.
    let emulated: u64 = stdout.lines().find_map(|l| l.strip_prefix("cpuid instructions emulated: ")).and_then(|n| n.parse().ok()).unwrap_or_else(|| panic!("{stdout}"));
    assert!(emulated > 0, "{stdout}");
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(doc["machine"]["cpu_level"], "x86-64-v3");
    let isa: Vec<&str> = doc["machine"]["isa"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    assert!(!isa.contains(&"avx512f") && !isa.contains(&"avx512_vnni") && !isa.contains(&"avx_vnni"), "{isa:?}");
}

/// `DROW_ORT_PROFILE=DIR/`: each session's per-operator profile (Chrome trace JSON) lands in
/// DIR when the session closes; a directory that is not there is one clear error.
#[test]
fn drow_ort_profile_writes_each_sessions_operator_trace() {
    let dir = tempfile::tempdir().unwrap();
    let run = |prefix: &str| {
        std::process::Command::new(bin("drow"))
            .args(["bench", "--models", "drow3-t1-w25", "--threads", "1", "--frames", "2", "--warmup", "1", "--screen", "off"])
            .env("DROW_ORT_PROFILE", prefix)
            .output()
            .expect("drow binary runs")
    };
    let out = run(&format!("{}/", dir.path().display()));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let traces: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(traces.len(), 1, "{traces:?}");
    let name = traces[0].file_name().unwrap().to_string_lossy().into_owned();
    assert!(name.starts_with("drow3-t1-w25") && name.ends_with(".json"), "{name}");
    let events: Vec<serde_json::Value> = serde_json::from_str(&std::fs::read_to_string(&traces[0]).unwrap()).unwrap();
    // 3 warm-up and 2 timed scans, one model run each, and the convolutions inside them.
    let runs = events.iter().filter(|e| e["name"] == "model_run").count();
    let convs = events.iter().filter(|e| e["cat"] == "Node" && e["args"]["op_name"] == "Conv").count();
    assert!(runs >= 3 && convs >= runs, "{runs} runs, {convs} convolutions in {name}");

    let out = run(&format!("{}/missing/", dir.path().display()));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("DROW_ORT_PROFILE") && stderr.contains("missing") && !stderr.contains("panicked"), "{stderr}");
}
