//! Shared fixtures: the `drow` binary, the training Python, and one smoke-trained model.

use drow_runtime::model::DrowModel;
use drow_runtime::runtime::RuntimeOptions;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

#[path = "../support/processes.rs"]
mod processes;
pub use processes::*;

/// The repository root.
pub fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Runs `drow ARGS...`.
pub fn drow(args: &[&str]) -> Output {
    Command::new(bin("drow")).args(args).output().expect("drow binary runs")
}

/// Runs `drow ARGS...`, asserting success; returns stdout.
pub fn drow_ok(args: &[&str]) -> String {
    let out = drow(args);
    assert!(out.status.success(), "drow {args:?} failed:\n{}\n{}", String::from_utf8_lossy(&out.stderr), String::from_utf8_lossy(&out.stdout));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Runs `drow ARGS...`, asserting failure with one `drow: error:` line; returns that line.
pub fn drow_err(args: &[&str]) -> String {
    let out = drow(args);
    assert!(!out.status.success(), "drow {args:?} should have failed");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let lines: Vec<&str> = stderr.lines().filter(|l| l.starts_with("drow: error:")).collect();
    assert_eq!(lines.len(), 1, "one error line expected:\n{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    lines[0].to_string()
}

/// `drow detect --model MODEL --data DATA --out - --threads 1 EXTRA...`, asserting success;
/// returns its stderr (where it says how many beams the network evaluated).
pub fn detect_stderr(model: &Path, data: &str, extra: &[&str]) -> String {
    let out = Command::new(bin("drow"))
        .args(["detect", "--model", model.to_str().unwrap(), "--data", data, "--out", "-", "--threads", "1"])
        .args(extra)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Loads a model with one ONNX Runtime thread (the machine is shared).
pub fn load(path: &Path) -> drow_core::Result<DrowModel> {
    DrowModel::load(path, &RuntimeOptions { threads: 1, ..Default::default() })
}

/// The training interpreter: `DROW_PYTHON`, else the project venv's.
pub fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("DROW_PYTHON").filter(|p| !p.is_empty()) {
        return PathBuf::from(p);
    }
    let venv = repo().join(".venv/bin/python");
    assert!(venv.exists(), "{} is missing: run scripts/setup.sh --train (or set DROW_PYTHON)", venv.display());
    venv
}

/// What the smoke run made.
pub struct Smoke {
    /// The simulated dataset (`train/ val/ test/`).
    pub data: PathBuf,
    /// The exported fp32 and int8 models.
    pub fp32: PathBuf,
    pub int8: PathBuf,
    /// Scratch space beside them.
    pub dir: PathBuf,
}

/// A tiny dataset and a model trained on it with `train.py --smoke`, made once per test run.
pub fn smoke() -> &'static Smoke {
    static SMOKE: OnceLock<Smoke> = OnceLock::new();
    SMOKE.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("models-smoke");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let data = dir.join("sim");
        let (shards, out) = (dir.join("shards"), dir.join("model"));
        let s = |p: &Path| p.to_str().unwrap().to_string();
        drow_ok(&["sim", "--out", &s(&data), "--split", "--sequences", "3", "--frames", "40", "--seed", "1", "--label-every", "1"]);
        let stdout = drow_ok(&["dataset", "export", "--data", &s(&data), "--out", &s(&shards), "--negatives-per-frame", "20", "--seed", "1"]);
        assert!(stdout.contains("samples from"), "{stdout}");
        let train = Command::new(python())
            .arg(repo().join("scripts/train/train.py"))
            .args(["--shards", &s(&shards), "--out", &s(&out), "--smoke", "--threads", "1"])
            .env("OMP_NUM_THREADS", "1")
            .output()
            .expect("the training Python runs");
        assert!(
            train.status.success(),
            "train.py --smoke failed (run scripts/setup.sh --train?):\n{}\n{}",
            String::from_utf8_lossy(&train.stderr),
            String::from_utf8_lossy(&train.stdout)
        );
        Smoke { data, fp32: out.join("drow3-t1.onnx"), int8: out.join("drow3-t1-int8.onnx"), dir }
    })
}
