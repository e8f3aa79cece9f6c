//! The workspace's walls: what each crate may pull in, checked on the resolved dependency graph
//! (`cargo tree`), so that a dependency added in the wrong room fails the suite, not a user's
//! build. A consumer of the detections depends on `drow-ipc` alone.

use std::collections::BTreeSet;
use std::process::Command;

/// Every package in the normal (non-dev) dependency closure of `package`, by name.
fn closure(package: &str) -> BTreeSet<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args(["tree", "--locked", "--offline", "-p", package, "-e", "normal,build", "--prefix", "none", "--format", "{p}"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo tree runs");
    assert!(out.status.success(), "cargo tree -p {package} failed: {}", String::from_utf8_lossy(&out.stderr));
    let names: BTreeSet<String> =
        String::from_utf8_lossy(&out.stdout).lines().filter_map(|l| l.split_whitespace().next()).map(str::to_string).collect();
    assert!(names.contains(package), "cargo tree -p {package} did not list the package itself: {names:?}");
    names
}

fn assert_none_of(package: &str, forbidden: &[&str]) {
    let deps = closure(package);
    let found: Vec<&&str> = forbidden.iter().filter(|f| deps.contains(**f)).collect();
    assert!(found.is_empty(), "{package} depends (directly or not) on {found:?}; its closure: {deps:?}");
}

#[test]
fn a_consumer_needs_no_onnx_runtime_plotting_or_randomness() {
    assert_none_of("drow-ipc", &["ort", "ort-sys", "plotters", "rand", "rand_core", "drow-runtime", "drow-sim", "drow-plot", "drow-io"]);
}

#[test]
fn the_core_knows_no_ipc_runtime_plotting_or_command_line() {
    assert_none_of("drow-core", &["iceoryx2", "ort", "plotters", "clap", "rand", "drow-ipc"]);
}

#[test]
fn only_the_inference_worker_and_the_drow_command_link_onnx_runtime() {
    for service in ["scan-ingest", "cutout-builder", "voting-publisher", "tracker", "drow-service", "drow-io", "drow-sim", "drow-plot"] {
        assert_none_of(service, &["ort", "drow-runtime"]);
    }
    for linker in ["inference-worker", "drow"] {
        assert!(closure(linker).contains("ort"), "{linker} should link ONNX Runtime");
    }
}
