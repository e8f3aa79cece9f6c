//! `drow soak`: the whole service set (`config/soak.toml`: the simulator as a 40 Hz, 1081-beam
//! Hokuyo UTM-30LX, the int8 T=1 model, the tracker) in real time for a while, sampling every
//! process of the set — resident memory, open descriptors, the shared memory it maps — and each
//! topic's rate, drops and end-to-end latency. It fails (non-zero) if, after the baseline, the
//! set's memory grows by more than `--max-growth`, descriptors leak, latency grows (a queue
//! filling up) or a service restarts. `scripts/soak.sh` runs it from a fresh build.

use drow_core::model::resolve_model_path;
use drow_ipc::contract::{Mode, Stage};
use drow_ipc::logging::print_line;
use drow_ipc::transport::shutdown_requested;
use drow_service::launch::LaunchConfig;
use drow_service::profile::{spawn_collectors, Profiler, Report};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const SOAK_CONFIG: &str = include_str!("../../../config/soak.toml");

#[derive(clap::Args)]
pub struct Args {
    /// How long to run, minutes.
    #[arg(long, default_value_t = 10.0)]
    minutes: f64,
    /// Seconds between samples.
    #[arg(long, default_value_t = 10.0)]
    sample_s: f64,
    /// The sample the growth is measured from, seconds after the start (start-up allocations
    /// and ONNX Runtime's arena settle in the first minute).
    #[arg(long, default_value_t = 60.0)]
    baseline_s: f64,
    /// Largest allowed growth of the set's memory (resident plus shared) after the baseline.
    #[arg(long, default_value_t = 0.05)]
    max_growth: f64,
    /// Directory of the service binaries (default: next to this `drow`).
    #[arg(long)]
    bin_dir: Option<PathBuf>,
}

/// One process of the set at one moment.
#[derive(Clone, Debug)]
struct ProcSample {
    name: String,
    rss_kb: u64,
    fds: usize,
}

/// The set at one moment.
#[derive(Clone, Debug)]
struct Sample {
    t_s: f64,
    procs: BTreeMap<u32, ProcSample>,
    shm_bytes: u64,
    report: Report,
}

impl Sample {
    fn rss_kb(&self) -> u64 {
        self.procs.values().map(|p| p.rss_kb).sum()
    }
    fn fds(&self) -> usize {
        self.procs.values().map(|p| p.fds).sum()
    }
    fn memory_kb(&self) -> u64 {
        self.rss_kb() + self.shm_bytes / 1024
    }
    fn e2e_p50_ms(&self) -> Option<f64> {
        self.report.end_to_end().map(|r| r.p50_ns as f64 * 1e-6)
    }
}

/// The processes this one started (the supervisor's children, over all its threads).
fn children() -> Vec<u32> {
    let mut out = Vec::new();
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else { return out };
    for task in tasks.flatten() {
        if let Ok(text) = std::fs::read_to_string(task.path().join("children")) {
            out.extend(text.split_whitespace().filter_map(|p| p.parse::<u32>().ok()));
        }
    }
    out.sort_unstable();
    out.dedup();
    out
}

fn proc_sample(pid: u32) -> Option<ProcSample> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let field = |k: &str| status.lines().find_map(|l| l.strip_prefix(k)).map(str::trim);
    // argv[0]'s file name: `Name:` is cut at 15 characters ("inference-worke").
    let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
    let argv0 = String::from_utf8_lossy(cmdline.split(|&b| b == 0).next().unwrap_or_default()).into_owned();
    let name = Path::new(&argv0).file_name().map_or_else(|| field("Name:").unwrap_or_default().to_string(), |n| n.to_string_lossy().into_owned());
    let rss_kb = field("VmRSS:")?.trim_end_matches("kB").trim().parse().ok()?;
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count();
    Some(ProcSample { name, rss_kb, fds })
}

/// Bytes of the `/dev/shm` files the processes map (iceoryx2's segments), each counted once.
fn shm_bytes(pids: &[u32]) -> u64 {
    let mut files = BTreeSet::new();
    for pid in pids {
        if let Ok(maps) = std::fs::read_to_string(format!("/proc/{pid}/maps")) {
            files.extend(maps.lines().filter_map(|l| l.split_whitespace().nth(5)).filter(|p| p.starts_with("/dev/shm/")).map(str::to_owned));
        }
    }
    files.iter().filter_map(|f| std::fs::metadata(f).ok()).map(|m| m.len()).sum()
}

fn print_sample(s: &Sample) {
    let procs: Vec<String> = s.procs.values().map(|p| format!("{} {:.1}", p.name, p.rss_kb as f64 / 1024.0)).collect();
    let topics: Vec<String> = s
        .report
        .topics
        .iter()
        .map(|t| {
            let dropped = t.stage.index().map_or(0, |i| s.report.dropped[i]);
            format!("{} {:.1} Hz ({dropped} dropped)", t.stage.name(), t.hz)
        })
        .collect();
    print_line(&format!(
        "t={:>5.0} s  RSS {:.1} MB [{}]  fds {}  shm {:.1} MB  e2e p50 {}  {}",
        s.t_s,
        s.rss_kb() as f64 / 1024.0,
        procs.join(", "),
        s.fds(),
        s.shm_bytes as f64 / 1048576.0,
        s.e2e_p50_ms().map_or("-".into(), |v| format!("{v:.1} ms")),
        topics.join(", ")
    ));
}

/// The verdicts of a run: a line each, and whether all hold.
fn verdicts(samples: &[Sample], baseline_s: f64, max_growth: f64, restarts: u32) -> (Vec<String>, bool) {
    let mut lines = Vec::new();
    let mut ok = true;
    let Some(base) = samples.iter().find(|s| s.t_s >= baseline_s).or(samples.first()) else {
        return (vec!["no sample taken".into()], false);
    };
    let last = samples.last().expect("a baseline implies a sample");
    let mut check = |good: bool, line: String| {
        ok &= good;
        lines.push(format!("{} {line}", if good { "ok  " } else { "FAIL" }));
    };
    let growth = last.memory_kb() as f64 / base.memory_kb().max(1) as f64 - 1.0;
    check(
        growth <= max_growth,
        format!(
            "memory (RSS + shared) {:.1} MB at t={:.0} s -> {:.1} MB at t={:.0} s: {:+.1}% (limit {:+.1}%)",
            base.memory_kb() as f64 / 1024.0,
            base.t_s,
            last.memory_kb() as f64 / 1024.0,
            last.t_s,
            growth * 100.0,
            max_growth * 100.0
        ),
    );
    let peak = samples.iter().filter(|s| s.t_s >= base.t_s).map(Sample::memory_kb).max().unwrap_or(0);
    check(true, format!("peak memory after the baseline {:.1} MB", peak as f64 / 1024.0));
    // A few descriptors come and go (log pipes, /proc reads); a leak grows with time.
    check(last.fds() <= base.fds() + 4, format!("open descriptors {} -> {}", base.fds(), last.fds()));
    if let (Some(a), Some(b)) = (base.e2e_p50_ms(), last.e2e_p50_ms()) {
        check(b <= 2.0 * a + 20.0, format!("end-to-end latency p50 {a:.1} ms -> {b:.1} ms (a queue filling up would grow it)"));
    } else {
        check(false, "no detections reached the end of the set".into());
    }
    check(restarts == 0, format!("service restarts: {restarts}"));
    (lines, ok)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.minutes.is_finite() && args.minutes > 0.0, "--minutes {}: need > 0", args.minutes);
    anyhow::ensure!(args.sample_s.is_finite() && args.sample_s >= 1.0, "--sample-s {}: need >= 1", args.sample_s);
    let mut config = LaunchConfig::from_toml(SOAK_CONFIG, Path::new("config/soak.toml (embedded)"))?;
    config.prefix = format!("soak-{}", std::process::id());
    let model = resolve_model_path("drow3-t1-int8");
    anyhow::ensure!(model.exists(), "the soak's model {} is missing", model.display());
    config.model = Some(model.clone());
    let plans = super::set::prepare(&config, Path::new("config/soak.toml"), args.bin_dir.clone())?;
    let (collectors, rx) = spawn_collectors(&config.prefix, Mode::Realtime, &Stage::PIPELINE)?;
    let set = super::set::start(plans, &config)?;
    print_line(&format!(
        "drow soak: simulator as {} -> {} on drow/{}/*, real time, {:.1} min, a sample every {:.0} s, growth measured from t={:.0} s",
        config.sensor,
        model.display(),
        config.prefix,
        args.minutes,
        args.sample_s,
        args.baseline_s
    ));
    let start = Instant::now();
    let end = start + Duration::from_secs_f64(args.minutes * 60.0);
    let mut samples = Vec::new();
    while Instant::now() < end && !shutdown_requested() && !set.is_finished() {
        let window_end = (Instant::now() + Duration::from_secs_f64(args.sample_s)).min(end);
        let mut profiler = Profiler::new(false);
        while Instant::now() < window_end && !shutdown_requested() {
            if let Ok(obs) = rx.recv_timeout(Duration::from_millis(50)) {
                profiler.observe(&obs);
            }
        }
        let pids = children();
        let sample = Sample {
            t_s: start.elapsed().as_secs_f64(),
            procs: pids.iter().filter_map(|&p| proc_sample(p).map(|s| (p, s))).collect(),
            shm_bytes: shm_bytes(&pids),
            report: profiler.report(),
        };
        print_sample(&sample);
        samples.push(sample);
    }
    let summary = set.finish("soak")?;
    collectors.stop()?;
    let restarts: u32 = summary.processes.iter().map(|(_, r, _)| *r).sum();
    let (lines, ok) = verdicts(&samples, args.baseline_s, args.max_growth, restarts);
    for l in &lines {
        print_line(l);
    }
    anyhow::ensure!(ok, "the soak failed: {}", lines.iter().filter(|l| l.starts_with("FAIL")).cloned().collect::<Vec<_>>().join("; "));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use drow_service::profile::Row;

    fn sample(t_s: f64, rss_kb: u64, fds: usize, e2e_ms: u64) -> Sample {
        let e2e = Row {
            name: "end to end (scan read -> detections out)".into(),
            count: 10,
            p50_ns: e2e_ms * 1_000_000,
            p90_ns: e2e_ms * 1_000_000,
            p99_ns: e2e_ms * 1_000_000,
            max_ns: e2e_ms * 1_000_000,
        };
        let procs = BTreeMap::from([(1, ProcSample { name: "inference-worker".into(), rss_kb, fds })]);
        Sample { t_s, procs, shm_bytes: 0, report: Report { rows: vec![e2e], topics: vec![], dropped: [0; 5] } }
    }

    #[test]
    fn growth_after_the_baseline_leaks_and_restarts_fail_the_soak() {
        let flat = [sample(10.0, 200_000, 40, 300), sample(60.0, 100_000, 40, 250), sample(120.0, 104_000, 41, 260)];
        let (lines, ok) = verdicts(&flat, 60.0, 0.05, 0);
        assert!(ok, "start-up growth before the baseline does not count: {lines:?}");
        let grown = [sample(60.0, 100_000, 40, 250), sample(120.0, 106_000, 40, 250)];
        assert!(!verdicts(&grown, 60.0, 0.05, 0).1, "6% growth");
        let leak = [sample(60.0, 100_000, 40, 250), sample(120.0, 100_000, 60, 250)];
        assert!(!verdicts(&leak, 60.0, 0.05, 0).1, "20 descriptors more");
        let queue = [sample(60.0, 100_000, 40, 250), sample(120.0, 100_000, 40, 900)];
        assert!(!verdicts(&queue, 60.0, 0.05, 0).1, "latency grown 3.6x");
        assert!(!verdicts(&flat, 60.0, 0.05, 1).1, "a restart");
        assert!(!verdicts(&[], 60.0, 0.05, 0).1, "no sample");
    }
}
