//! `drow profile`: subscribe alongside a running service set (to every topic) and print per
//! stage and end to end latency percentiles, throughput and drops from the header stamps;
//! `--trace` writes a Chrome/Perfetto trace. `--light` subscribes to the outputs only.

use drow_ipc::contract::{Mode, Stage};
use drow_ipc::transport::shutdown_requested;
use drow_service::profile::{spawn_collectors, Profiler};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(clap::Args)]
pub struct Args {
    /// Service prefix of the running set.
    #[arg(long, default_value = "default")]
    prefix: String,
    /// The set's mode (realtime or lossless); opening the other is refused.
    #[arg(long, default_value = "realtime")]
    mode: Mode,
    /// How long to listen, seconds (Ctrl-C ends early).
    #[arg(long, default_value_t = 10.0)]
    duration: f64,
    /// Also write a Chrome/Perfetto trace (JSON trace events) here.
    #[arg(long, value_name = "FILE.json")]
    trace: Option<PathBuf>,
    /// Subscribe to the detections and tracks only: their headers carry every stage's stamps,
    /// and the services keep the subscribers they have without a profiler (on few cores each
    /// extra one is a wake-up inside the hops measured). No rates of the other topics.
    #[arg(long)]
    light: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.duration.is_finite() && args.duration > 0.0, "--duration {}: need seconds > 0", args.duration);
    drow_ipc::transport::install_signal_handler();
    let topics: &[Stage] = if args.light { &[Stage::VotingPublisher, Stage::Tracker] } else { &Stage::PIPELINE };
    let (collectors, rx) = spawn_collectors(&args.prefix, args.mode, topics)?;
    eprintln!("drow profile: listening to drow/{}/* for {:.1} s", args.prefix, args.duration);
    let mut profiler = Profiler::observing(args.trace.is_some(), topics);
    let end = Instant::now() + Duration::from_secs_f64(args.duration);
    while Instant::now() < end && !shutdown_requested() {
        if let Ok(obs) = rx.recv_timeout(Duration::from_millis(50)) {
            profiler.observe(&obs);
        }
    }
    collectors.stop()?;
    let report = profiler.report();
    if report.topics.is_empty() {
        anyhow::bail!("nothing arrived on drow/{}/* within {:.1} s: is the set running, with this prefix and mode?", args.prefix, args.duration);
    }
    print!("{report}");
    if let Some(path) = &args.trace {
        profiler.write_trace(path)?;
        eprintln!("drow profile: trace written to {} (open in ui.perfetto.dev or chrome://tracing)", path.display());
    }
    Ok(())
}
