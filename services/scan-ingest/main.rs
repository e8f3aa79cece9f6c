//! `scan-ingest`: the first DROW service. Replays a DROW-format sequence, a ROS1 bag or the
//! simulator, or reads a live Hokuyo scanner, and publishes its scans (with odometry in the
//! header) on `drow/<prefix>/scans`.
//!
//! `scan-ingest --prefix front --path ../shared/data/leigh/leigh_pos1 --loop` (`--kind sequence`)
//! `scan-ingest --prefix front --kind bag --path x.bag --topic /scan --mode lossless --fast [--exactly-once]`
//! `scan-ingest --prefix demo --kind sim --world office --profile sick-s300 --seed 1`
//! `scan-ingest --prefix front --kind hokuyo --address 192.168.0.10:10940` (or `--serial /dev/ttyACM0`)
//!
//! Exits on SIGINT/SIGTERM or when the source ends, printing a one-line summary.

use anyhow::Context;
use clap::Parser;
use drow_core::sensor::SensorProfile;
use drow_ipc::contract::{FrameId, Mode, Scans, Stage};
use drow_ipc::transport::StageNode;
use drow_service::ingest::{self, IngestOptions, SourceConfig};
use drow_service::resend::Resender;
use drow_service::stages::StageArgs;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "scan-ingest",
    version,
    about = "Publish laser scans from a recording, a ROS1 bag, the simulator or a live Hokuyo on drow/<prefix>/scans",
    after_help = "This stage has no input to poll: with --spin-us (or the launch config's spin_us) set, the stages after it poll, and it yields its core between sending a scan and notifying, so that a stage polling on the same core takes the scan first."
)]
struct Args {
    /// Prefix, mode, --min-subscribers and --spin-us (see the text after the options).
    #[command(flatten)]
    stage: StageArgs,
    /// The source: the fields of a launch config's `[source]` table, as flags.
    #[command(flatten)]
    source: SourceConfig,
    /// Sensor profile (name or TOML) of a sequence without .sensor.json; rate for bags (a
    /// Hokuyo reports its own geometry).
    #[arg(long, default_value = "sick-s300")]
    sensor: String,
    /// Stop after this many frames.
    #[arg(long)]
    max_frames: Option<u64>,
    /// Frame id written into every header.
    #[arg(long, default_value = "laser")]
    frame_id: String,
    /// Lossless mode: keep each frame until the voting publisher has published it, and send
    /// again what a restarted stage lost, so that every frame is published exactly once
    /// through crashes of the middle stages (needs a voting publisher on the prefix; its
    /// --min-subscribers must count this subscription to its detections).
    #[arg(long)]
    exactly_once: bool,
}

/// Opens the source and the port; returns the replay loop.
fn setup(args: Args) -> anyhow::Result<impl FnOnce() -> anyhow::Result<()>> {
    anyhow::ensure!(!args.exactly_once || args.stage.mode == Mode::Lossless, "--exactly-once needs --mode lossless (real time never re-sends)");
    let source = args.source;
    source.validate(std::path::Path::new("command line"))?;
    let sensor = SensorProfile::load(&args.sensor)?;
    let mut scans = source.open(&sensor)?;
    let options = args.stage.transport()?;
    let polling = !options.spin.is_zero();
    let node = StageNode::new(Stage::ScanIngest, &args.stage.prefix, options)?;
    let mut output = node.output::<Scans>(sensor.n_beams)?;
    output.yield_before_notify(polling);
    tracing::info!("{} -> {} ({} mode)", scans.describe(), output.name(), args.stage.mode);
    let ingest_options = IngestOptions {
        pacing: source.pacing(),
        looping: source.looping,
        max_frames: args.max_frames,
        frame_id: FrameId::new(&args.frame_id)?,
        ..Default::default()
    };
    let mut resender = args.exactly_once.then(|| Resender::new(&node, ingest_options.stream_id)).transpose()?;
    Ok(move || {
        let _node = node;
        let summary = ingest::run(scans.as_mut(), &mut output, &ingest_options, resender.as_mut()).context("replay failed")?;
        drow_ipc::logging::print_line(&format!("scan-ingest: {summary}"));
        Ok(())
    })
}

fn main() -> ExitCode {
    drow_ipc::logging::init();
    let args = Args::parse();
    drow_ipc::logging::run_service("scan-ingest", || setup(args))
}
