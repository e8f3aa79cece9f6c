//! `tracker`: the fifth DROW service. Joins the detections of one or more scanners
//! (`drow/<prefix>/detections`) into tracks with identities and velocities in the odometry frame
//! and publishes them on `drow/<own prefix>/tracks` (see `drow_service::stages::tracking`).
//!
//! `tracker --prefix front` (the scanner's own detections, scanner at the robot's origin)
//! `tracker --prefix robot --scanner front@0.3,0,0 --scanner rear@-0.3,0,3.1416` (two scanners fused)
//! `tracker --prefix eval --tracker config/tracker.toml --jsonl tracks.jsonl --sequence-name leigh_pos1`
//!
//! Exits on SIGINT/SIGTERM (or at the end of a lossless replay), printing a one-line summary
//! (to stderr when the JSON lines go to stdout).

use clap::Parser;
use drow_core::track::{Tracker, TrackerParams};
use drow_ipc::contract::{Detections, Stage, Tracks};
use drow_ipc::transport::StageNode;
use drow_service::stages::tracking::{ScannerInput, TrackSinks};
use drow_service::stages::{open_jsonl, StageArgs};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "tracker", version, about = "Tracks from drow/<prefix>/detections of one or more scanners, on drow/<prefix>/tracks")]
struct Args {
    #[command(flatten)]
    stage: StageArgs,
    /// A scanner to track with: its prefix, optionally with its mounting pose on the robot,
    /// PREFIX@X,Y,YAW (metres, radians; x forward, y left). Repeat for several scanners
    /// [default: this stage's --prefix, at the robot's origin].
    #[arg(long = "scanner", value_name = "PREFIX[@X,Y,YAW]")]
    scanners: Vec<ScannerInput>,
    /// Tracker parameters (TOML) [default: the embedded config/tracker.toml].
    #[arg(long, value_name = "FILE")]
    tracker: Option<PathBuf>,
    /// Also write every update's tracks as JSON lines (`drow track`'s format), `-` for stdout.
    #[arg(long, value_name = "FILE")]
    jsonl: Option<PathBuf>,
    /// Sequence name written into the JSON lines [default: the prefix].
    #[arg(long)]
    sequence_name: Option<String>,
}

/// Reads the parameters, opens the sinks and the ports; returns the loop.
fn setup(args: Args) -> anyhow::Result<impl FnOnce() -> anyhow::Result<()>> {
    let params = match &args.tracker {
        Some(file) => TrackerParams::load(file)?,
        None => TrackerParams::default(),
    };
    let tracker = Tracker::new(params)?;
    let scanners = if args.scanners.is_empty() {
        vec![args.stage.prefix.parse::<ScannerInput>().map_err(anyhow::Error::msg)?]
    } else {
        args.scanners.clone()
    };
    let mut seen = std::collections::HashSet::new();
    for s in &scanners {
        anyhow::ensure!(seen.insert(s.prefix.as_str()), "--scanner {}: named twice", s.prefix);
    }
    let (jsonl, to_stdout) = match &args.jsonl {
        Some(p) => {
            let (w, to_stdout) = open_jsonl(p)?;
            (Some((w, args.sequence_name.clone().unwrap_or_else(|| args.stage.prefix.clone()))), to_stdout)
        }
        None => (None, false),
    };
    let node = StageNode::new(Stage::Tracker, &args.stage.prefix, args.stage.transport()?)?;
    let mut inputs = scanners.iter().map(|s| node.input_from::<Detections>(&s.prefix)).collect::<Result<Vec<_>, _>>()?;
    let mut output = node.output::<Tracks>(64)?;
    let names: Vec<&str> = inputs.iter().map(|i| i.name()).collect();
    tracing::info!("{} -> {} ({} mode)", names.join(" + "), output.name(), args.stage.mode);
    Ok(move || {
        let _node = node;
        let summary = drow_service::stages::tracking::run(&mut inputs, &scanners, &mut output, tracker, TrackSinks { jsonl }, args.stage.mode)?;
        drow_ipc::logging::print_summary(&summary.to_string(), to_stdout);
        Ok(())
    })
}

fn main() -> ExitCode {
    drow_ipc::logging::init();
    let args = Args::parse();
    drow_ipc::logging::run_service("tracker", || setup(args))
}
