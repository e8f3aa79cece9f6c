//! `scan-ingest`: the first DROW service. Replays a DROW-format sequence or a ROS1 bag and
//! publishes its scans (with odometry in the header) on `drow/<prefix>/scans`.
//!
//! `scan-ingest --prefix front --sequence ../shared/data/leigh/leigh_pos1 --loop`
//! `scan-ingest --prefix front --bag x.bag --topic /scan --mode lossless --fast`
//! `scan-ingest --prefix demo --source sim --world office --profile sick-s300 --seed 1`
//!
//! Exits on SIGINT/SIGTERM or when the source ends, printing a one-line summary.

use anyhow::Context;
use clap::Parser;
use drow_core::sensor::SensorProfile;
use drow_ipc::contract::{FrameId, Mode, Scans, Stage};
use drow_ipc::transport::{StageNode, TransportOptions};
use drow_service::ingest::{self, IngestOptions, SourceConfig, SourceKind};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["sequence", "bag", "source"])))]
#[command(name = "scan-ingest", version, about = "Publish laser scans from a recording or ROS1 bag on drow/<prefix>/scans")]
struct Args {
    /// Service prefix: services are drow/<prefix>/scans, .../cutouts, ...
    #[arg(long, default_value = "default")]
    prefix: String,
    /// realtime (latest frame wins) or lossless (wait for the pipeline; for evaluation replays).
    #[arg(long, default_value = "realtime")]
    mode: Mode,
    /// Replay a DROW-format sequence (prefix or .csv).
    #[arg(long, conflicts_with_all = ["bag", "source"])]
    sequence: Option<PathBuf>,
    /// Replay a ROS1 bag (needs --topic).
    #[arg(long, requires = "topic", conflicts_with = "source")]
    bag: Option<PathBuf>,
    /// A live source instead of a recording: `sim` (the scan simulator, at the sensor's rate).
    #[arg(long, value_parser = ["sim"])]
    source: Option<String>,
    /// Simulator: world preset (care-home-aisle, office, open-hall) or world TOML.
    #[arg(long, requires = "source")]
    world: Option<String>,
    /// Simulator: sensor profile (default: --sensor).
    #[arg(long, requires = "source")]
    profile: Option<String>,
    /// Simulator: seed.
    #[arg(long, requires = "source")]
    seed: Option<u64>,
    /// The bag's sensor_msgs/LaserScan topic.
    #[arg(long)]
    topic: Option<String>,
    /// The bag's nav_msgs/Odometry topic (default: its first Odometry topic, if any).
    #[arg(long)]
    odom_topic: Option<String>,
    /// Sensor profile (name or TOML) of a sequence without .sensor.json; rate for bags.
    #[arg(long, default_value = "sick-s300")]
    sensor: String,
    /// Replay speed over the recorded pace.
    #[arg(long, conflicts_with = "fast")]
    speed: Option<f64>,
    /// Replay as fast as the pipeline takes it.
    #[arg(long)]
    fast: bool,
    /// Start over at the end of the source.
    #[arg(long = "loop")]
    looping: bool,
    /// Stop after this many frames.
    #[arg(long)]
    max_frames: Option<u64>,
    /// Frame id written into every header.
    #[arg(long, default_value = "laser")]
    frame_id: String,
    /// Lossless mode: subscribers to wait for before the first frame.
    #[arg(long, default_value_t = 1)]
    min_subscribers: usize,
}

/// Opens the source and the port; returns the replay loop.
fn setup(args: Args) -> anyhow::Result<impl FnOnce() -> anyhow::Result<()>> {
    let kind = match (&args.bag, &args.source) {
        (Some(_), _) => SourceKind::Bag,
        (None, Some(_)) => SourceKind::Sim,
        (None, None) => SourceKind::Sequence,
    };
    let source = SourceConfig {
        kind,
        path: args.bag.clone().or(args.sequence.clone()).unwrap_or_default(),
        world: args.world.clone(),
        profile: args.profile.clone(),
        seed: args.seed,
        topic: args.topic.clone(),
        odom_topic: args.odom_topic.clone(),
        speed: args.speed,
        fast: args.fast,
        looping: args.looping,
    };
    source.validate(std::path::Path::new("command line"))?;
    let sensor = SensorProfile::load(&args.sensor)?;
    let mut scans = source.open(&sensor)?;
    let options = TransportOptions { min_subscribers: args.min_subscribers, ..TransportOptions::with_mode(args.mode) };
    let node = StageNode::new(Stage::ScanIngest, &args.prefix, options)?;
    let mut output = node.output::<Scans>(sensor.n_beams)?;
    tracing::info!("{} -> {} ({} mode)", scans.describe(), output.name(), args.mode);
    let ingest_options = IngestOptions {
        pacing: source.pacing(),
        looping: source.looping,
        max_frames: args.max_frames,
        frame_id: FrameId::new(&args.frame_id)?,
        ..Default::default()
    };
    Ok(move || {
        let _node = node;
        let summary = ingest::run(scans.as_mut(), &mut output, &ingest_options).context("replay failed")?;
        drow_ipc::logging::print_line(&format!("scan-ingest: {summary}"));
        Ok(())
    })
}

fn main() -> ExitCode {
    drow_ipc::logging::init();
    let args = Args::parse();
    drow_ipc::logging::run_service("scan-ingest", || setup(args))
}
