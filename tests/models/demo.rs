//! `drow demo`, the README's first command: the four services on the live simulator with the
//! shipped temporal int8 model and its screen (or another model) detect persons and report
//! latency; a reader that goes away (`| head`) ends the demo cleanly, its services stopped.

use std::path::Path;
use std::process::Command;
use std::time::Duration;
use super::common::{bin, processes_with, wait_with_timeout};

/// `drow demo --duration 8 ARGS...` must succeed, name `model` first, show persons above the
/// model's thresholds and confirmed tracks, and end with its latency report; its stdout.
fn demo_detects_persons(args: &[&str], model: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("models/{model}.onnx"));
    assert!(path.exists(), "{} is shipped with the repository", path.display());
    let out = Command::new(bin("drow")).args(["demo", "--duration", "8"]).args(args).output().expect("drow demo runs");
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "drow demo failed: {:?}\n{stderr}\n{stdout}", out.status);
    assert!(stdout.lines().next().is_some_and(|l| l.contains(&format!("{model}.onnx"))), "the demo names its model:\n{stdout}");
    let persons = stdout.lines().filter(|l| l.contains("above the model's thresholds (class ROS x, y m, p): person (")).count();
    assert!(persons > 0, "no frame with a person detection above the model's threshold in 8 s of the simulated care home:\n{stdout}");
    let tracked = stdout.lines().filter(|l| l.contains("tracks: #")).count();
    assert!(tracked > 0, "no frame with a confirmed track in 8 s of the simulated care home:\n{stdout}");
    assert!(stdout.contains("latency (ms)") && stdout.contains("detections (by voting-publisher)"), "latency report:\n{stdout}");
    stdout
}

#[test]
fn the_demo_detects_persons_with_the_screened_temporal_model_and_reports_latency() {
    let stdout = demo_detects_persons(&[], "drow3-lf-t5-int8");
    let screened = stdout.lines().find(|l| l.starts_with("inference-worker: beam gate off, screen ")).unwrap_or_default();
    assert!(screened.contains("drow3-t1-w25-int8.onnx at foreground 0.01"), "the worker ran config/demo.toml's screen:\n{stdout}");
    // The simulator starts once the set is ready, so its first scan finds the inference worker
    // listening (a real-time stream waits for nobody: before, the worker was still loading its
    // two models and missed it).
    let first = stdout.lines().find(|l| l.starts_with("frame ")).unwrap_or_default();
    assert!(first.starts_with("frame    0 seq    0 "), "the first scan reaches the detections:\n{stdout}");
}

#[test]
fn another_model_runs_with_its_own_screen_unless_one_is_given() {
    let stdout = demo_detects_persons(&["--model", "drow3-t1-int8", "--threads", "1"], "drow3-t1-int8");
    assert!(!stdout.contains("inference-worker: beam gate off, screen"), "drow3-t1-int8 names no screen:\n{stdout}");
}

#[test]
fn a_malformed_screen_is_a_usage_error_before_anything_starts() {
    let out = Command::new(bin("drow")).args(["demo", "--screen", "drow3-t1-w25"]).output().expect("drow demo runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("expected model, off, or M.onnx,MIN_FG"), "{stderr}");
}

/// `drow demo --duration 60` as `configure` sets it up, run until it exits (at most 30 s,
/// `why` it should stop by then): its status, its stderr and the prefix of its services.
fn demo_until_it_stops(configure: impl FnOnce(&mut Command), why: &str) -> (std::process::ExitStatus, String, String) {
    let mut command = Command::new(bin("drow"));
    command.args(["demo", "--duration", "60"]).stderr(std::process::Stdio::piped());
    configure(&mut command);
    let mut demo = command.spawn().expect("drow demo starts");
    let prefix = format!("demo-{}", demo.id());
    let stderr = demo.stderr.take().unwrap();
    let stderr = std::thread::spawn(move || std::io::read_to_string(stderr).unwrap_or_default());
    let status = wait_with_timeout(&mut demo, Duration::from_secs(30)).expect(why);
    (status, stderr.join().unwrap(), prefix)
}

#[test]
fn a_closed_stdout_ends_the_demo_cleanly_with_its_services_stopped() {
    // `drow demo | head` once the reader has gone: the read end is closed before the start.
    let (reader, writer) = std::io::pipe().expect("pipe");
    drop(reader);
    let (status, stderr, prefix) = demo_until_it_stops(
        |c| {
            c.stdout(writer);
        },
        "drow demo stops once nobody reads its output",
    );
    assert!(!stderr.contains("panicked"), "drow demo panicked on a closed stdout:\n{stderr}");
    assert!(status.success(), "{status:?}\n{stderr}");
    assert_eq!(processes_with(&prefix), Vec::<u32>::new(), "services of {prefix} outlived the demo");
}

#[test]
fn a_service_that_cannot_start_stops_the_demo_with_its_error() {
    // ONNX Runtime's library is missing: the inference worker fails the same way at every start.
    let missing = tempfile::tempdir().unwrap().path().join("libonnxruntime.so");
    let (status, stderr, prefix) = demo_until_it_stops(
        |c| {
            c.env("ORT_DYLIB_PATH", &missing).stdout(std::process::Stdio::null());
        },
        "drow demo stops long before its 60 s",
    );
    assert!(!status.success(), "a set that cannot start must fail: {status:?}\n{stderr}");
    let last = stderr.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("drow: error:") && last.contains("inference-worker.0 cannot start") && last.contains(&missing.display().to_string()),
        "the last line names the stage and its error:\n{stderr}"
    );
    assert!(processes_with(&prefix).is_empty(), "services of {prefix} left running");
}
