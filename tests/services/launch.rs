//! `drow launch`: a killed child is restarted, SIGTERM stops everything, missing stages are named;
//! a closed log pipe neither kills the launcher nor blocks its children, and a terminal's Ctrl-C
//! (SIGINT to the whole group) stops them all.

use crate::common::*;
use drow_ipc::contract::Mode;
use std::process::{Command, Stdio};
use std::time::Duration;

fn pid_of(line: &str) -> u32 {
    let at = line.find("(pid ").expect("pid in line") + 5;
    line[at..].split(')').next().unwrap().parse().expect("pid")
}

fn write_config(dir: &std::path::Path, prefix: &str, bag: &std::path::Path, extra_stage: &str) -> std::path::PathBuf {
    let config = dir.join("launch.toml");
    std::fs::write(
        &config,
        format!(
            r#"prefix = "{prefix}"
sensor = "hokuyo-utm30lx"
stop_timeout_ms = 2000
[source]
kind = "bag"
path = "{}"
topic = "/scan"
loop = true
[restart]
initial_backoff_ms = 100
max_backoff_ms = 1000
[[stage]]
binary = "scan-ingest"
args = ["{{source}}", "--sensor", "{{sensor}}"]
{extra_stage}"#,
            bag.display()
        ),
    )
    .unwrap();
    config
}

/// A launch config of one `scan-ingest` looping over a 40-scan bag, on a prefix of its own:
/// (the folder holding both, the prefix, `drow launch` with piped stderr, not yet spawned).
fn looping_bag_set(tag: &str) -> (tempfile::TempDir, String, Command) {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("l.bag");
    write_scan_bag(&bag, &[16; 40]);
    let prefix = unique_prefix(tag);
    let config = write_config(dir.path(), &prefix, &bag, "");
    let mut launcher = Command::new(bin("drow"));
    launcher.args(["launch", "--config", config.to_str().unwrap()]).stderr(Stdio::piped());
    (dir, prefix, launcher)
}

#[test]
fn the_launcher_restarts_a_killed_child_and_stops_all_on_sigterm() {
    let (_dir, prefix, mut launcher) = looping_bag_set("launch");
    let (_node, mut input) = subscribe(&prefix, Mode::Realtime);
    let mut launcher = launcher.spawn().unwrap();
    let lines = stderr_lines(&mut launcher);
    let started = wait_for_line(&lines, "started scan-ingest.0 (pid ", Duration::from_secs(5)).expect("child started");
    let first = pid_of(&started);
    let a = next_frame(&mut input, Duration::from_secs(5)).expect("the child publishes");

    signal(first, libc::SIGKILL);
    wait_for_line(&lines, "scan-ingest.0 exited (signal 9); restarting in 100ms", Duration::from_secs(3)).expect("death noticed");
    let restarted = wait_for_line(&lines, "started scan-ingest.0 (pid ", Duration::from_secs(3)).expect("child restarted");
    let second = pid_of(&restarted);
    assert_ne!(first, second);
    let b = loop {
        let h = next_frame(&mut input, Duration::from_secs(3)).expect("the restarted child publishes");
        if h.stream_id != a.stream_id {
            break h;
        }
    };
    assert_ne!(a.stream_id, b.stream_id);
    assert_eq!(input.stats().restarts, 1);

    signal(launcher.id(), libc::SIGTERM);
    let status = wait_with_timeout(&mut launcher, Duration::from_secs(5)).expect("the launcher stops on SIGTERM");
    assert!(status.success(), "{status:?}");
    assert!(!alive(second), "the child was stopped with the launcher");
    // Its stderr was forwarded with the stage label; its exit summary was printed.
    // The forwarding thread may still be reading the launcher's last lines: wait for them.
    assert!(wait_for_line(&lines, "scan-ingest.0: 1 restart(s)", Duration::from_secs(3)).is_some(), "exit summary printed");
}

#[test]
fn the_launcher_holds_its_cpu_latency_request_while_the_set_runs() {
    use drow_service::launch::CpuLatencyRequest;
    if std::fs::OpenOptions::new().write(true).open(CpuLatencyRequest::DEVICE).is_err() {
        eprintln!("SKIPPED: {} is not writable here (it takes root or a udev rule)", CpuLatencyRequest::DEVICE);
        return;
    }
    // 7 us: a value no other process of the machine is likely to hold, so that the reading
    // shows this launcher's request (the kernel reports the smallest held).
    let (_dir, prefix, mut launcher) = looping_bag_set("cpu-latency");
    let (_node, mut input) = subscribe(&prefix, Mode::Realtime);
    let mut launcher = launcher.args(["--cpu-latency-us", "7"]).spawn().unwrap();
    let lines = stderr_lines(&mut launcher);
    next_frame(&mut input, Duration::from_secs(5)).expect("the set runs");
    assert!(CpuLatencyRequest::current().is_some_and(|us| us <= 7), "held: {:?}", CpuLatencyRequest::current());
    assert!(wait_for_line(&lines, "holding a CPU wake-up latency of 7 us", Duration::from_secs(1)).is_some());
    signal(launcher.id(), libc::SIGTERM);
    let status = wait_with_timeout(&mut launcher, Duration::from_secs(5)).expect("the launcher stops on SIGTERM");
    assert!(status.success(), "{status:?}");
    assert!(CpuLatencyRequest::current().is_some_and(|us| us != 7), "withdrawn with the set: {:?}", CpuLatencyRequest::current());
}

#[test]
fn a_stage_that_is_not_built_is_named_before_anything_starts() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("l.bag");
    write_scan_bag(&bag, &[4; 2]);
    let config = write_config(dir.path(), &unique_prefix("missing"), &bag, "[[stage]]\nbinary = \"cutout-builder-not-built\"\n");
    let out = Command::new(bin("drow")).args(["launch", "--config", config.to_str().unwrap()]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cutout-builder-not-built") && err.contains("not built"), "{err}");
    assert!(!err.contains("started"), "nothing was started: {err}");
}

#[test]
fn shipped_configs_parse_and_name_their_stages() {
    for name in ["drow-s300", "hokuyo-leigh", "hokuyo-ethernet", "rosbag2", "ros2"] {
        let path = std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/config/launch")).join(format!("{name}.toml"));
        let c = drow_service::launch::LaunchConfig::load(&path).unwrap();
        let bins: Vec<&str> = c.stages.iter().map(|s| s.binary.as_str()).collect();
        assert_eq!(bins[..5], ["scan-ingest", "cutout-builder", "inference-worker", "voting-publisher", "tracker"], "{name}");
        // The robot's live configs also run the viewer or the ROS 2 bridge.
        let extra: &[&str] = match name {
            "hokuyo-ethernet" => &["viewer"],
            "ros2" => &["ros2-bridge"],
            _ => &[],
        };
        assert_eq!(bins[5..], *extra, "{name}");
        let out = Command::new(bin("drow"))
            .args(["launch", "--dry-run", "--config", path.to_str().unwrap()])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        // The source starts once the rest of the set is ready; the others at once.
        assert!(text.contains("scan-ingest.0 (once the others are ready): ") && text.contains("--prefix"), "{text}");
        assert!(text.contains("cutout-builder.0: "), "{text}");
    }
}

#[test]
fn the_launcher_outlives_a_closed_log_pipe_and_stops_all_on_a_group_sigint() {
    use std::io::BufRead;
    use std::os::unix::process::CommandExt;
    let (_dir, prefix, mut launcher) = looping_bag_set("closedlog");
    let (_node, mut input) = subscribe(&prefix, Mode::Realtime);
    // Its own process group, as a shell pipeline's `drow launch ... 2>&1 | head` is.
    let mut launcher = launcher.process_group(0).spawn().unwrap();
    // Read the log up to the child's start, then close it: nobody reads the launcher any more.
    let stderr = launcher.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        std::io::BufReader::new(stderr).lines().map_while(Result::ok).find(|l| l.contains("started scan-ingest.0 (pid ")).map(|l| pid_of(&l))
    });
    let first = reader.join().unwrap().expect("child started");
    let a = next_frame(&mut input, Duration::from_secs(5)).expect("the child publishes");

    // The launcher now logs the death and the restart into the closed pipe, and the new child's
    // log lines go through its forwarding thread into the same closed pipe.
    signal(first, libc::SIGKILL);
    let b = loop {
        let h = next_frame(&mut input, Duration::from_secs(5)).expect("the child is restarted and publishes");
        if h.stream_id != a.stream_id {
            break h;
        }
    };
    assert!(alive(launcher.id()), "the launcher died of its closed log pipe");
    let children = children_of(launcher.id());
    assert_eq!(children.len(), 1, "one restarted child: {children:?}");
    assert_ne!(children[0], first);
    assert!(next_frame(&mut input, Duration::from_secs(3)).is_some_and(|h| h.stream_id == b.stream_id), "the restarted child keeps publishing");

    // Ctrl-C in a terminal: SIGINT to the whole group at once (the launcher leads it).
    signal_group(launcher.id(), libc::SIGINT);
    let status = wait_with_timeout(&mut launcher, Duration::from_secs(5)).expect("the launcher stops on a group SIGINT");
    assert!(status.success(), "{status:?}");
    assert!(!alive(children[0]), "the child was stopped with the launcher");
}

/// True while a process runs (a zombie left for an init that does not reap counts as gone).
fn running(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| s.rsplit_once(')').map(|(_, rest)| rest.trim_start().chars().next() != Some('Z')))
        .unwrap_or(false)
}

/// Chaos (issue 25): SIGKILL of the launcher itself leaves no orphan service (the kernel sends
/// each child SIGTERM, `PR_SET_PDEATHSIG`) and no stale shared memory that blocks the next start
/// on the same prefix.
#[test]
fn a_killed_launcher_leaves_no_orphan_and_the_next_set_on_its_prefix_starts() {
    let (_dir, prefix, mut cmd) = looping_bag_set("killedlauncher");
    let (_node, mut input) = subscribe(&prefix, Mode::Realtime);
    let mut launcher = cmd.spawn().unwrap();
    let lines = stderr_lines(&mut launcher);
    let child = pid_of(&wait_for_line(&lines, "started scan-ingest.0 (pid ", Duration::from_secs(5)).expect("child started"));
    let first = next_frame(&mut input, Duration::from_secs(5)).expect("the set publishes");

    signal(launcher.id(), libc::SIGKILL);
    launcher.wait().unwrap();
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    while running(child) {
        assert!(std::time::Instant::now() < deadline, "scan-ingest (pid {child}) outlived its killed launcher");
        std::thread::sleep(Duration::from_millis(50));
    }

    let mut again = cmd.spawn().unwrap();
    let _lines = stderr_lines(&mut again);
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    loop {
        let h = next_frame(&mut input, Duration::from_secs(5)).expect("the next set on the same prefix publishes");
        if h.stream_id != first.stream_id {
            break;
        }
        assert!(std::time::Instant::now() < deadline, "no frame of the new set");
    }
    signal(again.id(), libc::SIGTERM);
    let status = wait_with_timeout(&mut again, Duration::from_secs(5)).expect("the second launcher stops on SIGTERM");
    assert!(status.success(), "{status:?}");
}
