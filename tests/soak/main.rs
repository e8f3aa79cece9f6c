//! The 60 s soak of the reliability issue (`drow soak --minutes 1`, what `scripts/soak.sh` runs
//! for 10 minutes): the whole set on the simulated 40 Hz UTM-30LX with the int8 T=1 model, in
//! real time; the set's memory (resident plus shared), descriptors and end-to-end latency must
//! stay flat after the first 20 s, and no service may restart. Needs ONNX Runtime and the
//! shipped model (skips with a message without them).

#[path = "../support/processes.rs"]
mod processes;

use std::path::Path;
use std::process::Command;

#[test]
fn a_minute_of_the_whole_set_in_real_time_keeps_memory_descriptors_and_latency_flat() {
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/drow3-t1-int8.onnx");
    let ort = std::env::var_os("ORT_DYLIB_PATH").map(std::path::PathBuf::from).unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/libonnxruntime.so"));
    if !model.exists() || !ort.exists() {
        eprintln!("SKIPPED the soak: {} or {} is absent", model.display(), ort.display());
        return;
    }
    let out = Command::new(processes::bin("drow"))
        .args(["soak", "--minutes", "1", "--sample-s", "10", "--baseline-s", "20"])
        .env("ORT_DYLIB_PATH", &ort)
        .output()
        .expect("drow soak runs");
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "the soak failed:\n{stdout}\n{stderr}");
    let samples = stdout.lines().filter(|l| l.starts_with("t=")).count();
    assert!(samples >= 5, "a sample every 10 s: {stdout}");
    for verdict in ["ok   memory", "ok   open descriptors", "ok   end-to-end latency", "ok   service restarts: 0"] {
        assert!(stdout.contains(verdict), "{verdict:?} in:\n{stdout}");
    }
    assert!(stdout.contains("inference-worker") && stdout.contains("tracker"), "every process is sampled: {stdout}");
}
