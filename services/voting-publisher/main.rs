//! `voting-publisher`: the last DROW service. Joint voting of each frame's predictions from
//! `drow/<prefix>/predictions` (with the scan from `drow/<prefix>/scans`) into detections on
//! `drow/<prefix>/detections`, plus optional JSON-lines and UDP sinks (see
//! `drow_service::stages::voting`).
//!
//! `voting-publisher --prefix front --model models/drow3-t1.onnx --jsonl dets.jsonl --sequence-name leigh_pos1`
//! `voting-publisher --prefix front --voting config/voting.toml --udp 127.0.0.1:5600`
//! `voting-publisher --prefix front --model models/drow3-lf-t5.onnx --static-scene` (furniture suppressed)
//!
//! Exits on SIGINT/SIGTERM (or at the end of a lossless replay), printing a one-line summary
//! (to stderr when the JSON lines go to stdout).

use clap::Parser;
use drow_core::model::{resolve_model_path, OperatingThresholds};
use drow_core::gate::GateChoice;
use drow_core::voting::{StaticScene, Voter, VotingParams};
use drow_io::onnx_props::read_model_meta;
use drow_ipc::contract::{Detections, Mode, Predictions, Stage};
use drow_ipc::transport::StageNode;
use drow_service::stages::{last_jsonl_seq, open_jsonl, restarted, StageArgs};
use drow_service::stages::voting::StaticSceneArgs;
use drow_service::stages::voting::{Sinks, UdpSink, Voting};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(group(clap::ArgGroup::new("params").required(true).multiple(true).args(["model", "voting"])))]
#[command(name = "voting-publisher", version, about = "Joint voting of drow/<prefix>/predictions into drow/<prefix>/detections")]
struct Args {
    #[command(flatten)]
    stage: StageArgs,
    /// The model whose metadata holds the tuned voting parameters.
    #[arg(long, value_name = "M.onnx")]
    model: Option<String>,
    /// Voting parameters (TOML) instead of the model's.
    #[arg(long, value_name = "FILE")]
    voting: Option<PathBuf>,
    /// Also write detections as JSON lines (`drow eval`'s format) to this file, `-` for stdout.
    #[arg(long, value_name = "FILE")]
    jsonl: Option<PathBuf>,
    /// Sequence name written into the JSON lines [default: the prefix].
    #[arg(long)]
    sequence_name: Option<String>,
    /// Also send one JSON datagram per frame to HOST:PORT.
    #[arg(long, value_name = "HOST:PORT")]
    udp: Option<String>,
    #[command(flatten)]
    static_scene: StaticSceneArgs,
    /// The beam gate the inference worker runs (`model`: the model's own, `off`, or
    /// `STEP_M,WIDTH_M[,STRIDE]` as given to it): its stride scales the vote support.
    #[arg(long, value_name = "model|off|STEP_M,WIDTH_M[,STRIDE]", default_value = "model")]
    gate: GateChoice,
}

/// Reads the voting parameters, opens the sinks and the ports; returns the loop.
fn setup(args: Args) -> anyhow::Result<impl FnOnce() -> anyhow::Result<()>> {
    let meta = args.model.as_deref().map(|m| read_model_meta(&resolve_model_path(m))).transpose()?;
    let params = match (&args.voting, &meta) {
        (Some(file), _) => VotingParams::load(file)?,
        (None, Some(meta)) => meta.voting.clone(),
        (None, None) => unreachable!("clap requires --model or --voting"),
    };
    let stride = args.gate.resolve(meta.as_ref().and_then(|m| m.gate.as_ref())).map_or(1, |g| g.stride);
    let params = params.for_stride(stride);
    let thresholds = match meta.and_then(|m| m.thresholds) {
        Some(t) => t,
        None => {
            tracing::warn!("no operating thresholds in the model's metadata (drow eval --write-thresholds): flagging detections at 0.5");
            OperatingThresholds::fallback()
        }
    };
    let voter = Voter::new(params)?;
    let static_scene = args.static_scene.params()?.map(StaticScene::new).transpose()?;
    let (jsonl, to_stdout) = match &args.jsonl {
        Some(p) => {
            let (w, to_stdout) = open_jsonl(p)?;
            (Some(w), to_stdout)
        }
        None => (None, false),
    };
    // Lossless and restarted: the predecessor's lines stay, the re-sent frames are not written twice.
    let written_through_seq = match &args.jsonl {
        Some(p) if args.stage.mode == Mode::Lossless && restarted()? && p.as_os_str() != "-" => last_jsonl_seq(p)?,
        _ => None,
    };
    let sinks = Sinks {
        jsonl,
        written_through_seq,
        sequence_name: args.sequence_name.clone().unwrap_or_else(|| args.stage.prefix.clone()),
        udp: args.udp.as_deref().map(|t| UdpSink::new(t, &args.stage.prefix)).transpose()?,
    };
    let node = StageNode::new(Stage::VotingPublisher, &args.stage.prefix, args.stage.transport()?)?;
    let mut input = node.input::<Predictions>()?;
    let mut output = node.output::<Detections>(64)?;
    tracing::info!("{} -> {} ({} mode)", input.name(), output.name(), args.stage.mode);
    let transport = args.stage.transport()?;
    Ok(move || {
        let _node = node;
        let summary = drow_service::stages::voting::run(&mut input, &args.stage.prefix, transport, &mut output, Voting { voter, static_scene, thresholds }, sinks, args.stage.mode)?;
        drow_ipc::logging::print_summary(&summary.to_string(), to_stdout);
        Ok(())
    })
}

fn main() -> ExitCode {
    drow_ipc::logging::init();
    let args = Args::parse();
    drow_ipc::logging::run_service("voting-publisher", || setup(args))
}
