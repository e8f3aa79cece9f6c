//! `inference-worker`: the third DROW service. Runs the network (ONNX Runtime) on each frame's
//! cutouts from `drow/<prefix>/cutouts` and publishes class probabilities and votes on
//! `drow/<prefix>/predictions` (see `drow::stages::inference`).
//!
//! `inference-worker --prefix front --model models/drow3-t1.onnx --threads 2 [--device cuda]`
//!
//! Replicas (the launcher's `replicas = K`, or `--replica R --replicas K`) share the frames by
//! `frame % K == R`. Exits on SIGINT/SIGTERM (or at the end of a lossless replay), printing a
//! one-line summary.

use clap::Parser;
use drow::contract::{Cutouts, Predictions, Stage};
use drow::model::{resolve_model_path, DrowModel};
use drow::runtime::{Device, RuntimeOptions};
use drow::stages::{Shard, StageArgs};
use drow::transport::StageNode;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "inference-worker", version, about = "Run the DROW network on drow/<prefix>/cutouts, publishing drow/<prefix>/predictions")]
struct Args {
    #[command(flatten)]
    stage: StageArgs,
    /// Model file (.onnx) or the name of a shipped model (e.g. drow3-t1).
    #[arg(long, value_name = "M.onnx")]
    model: String,
    /// ONNX Runtime intra-op threads (0: all cores).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Execution provider: cpu, or cuda (an error if this ONNX Runtime has no CUDA).
    #[arg(long, value_enum, default_value_t = Device::Cpu)]
    device: Device,
    /// This replica, 0-based [default: $DROW_REPLICA or 0].
    #[arg(long, requires = "replicas")]
    replica: Option<usize>,
    /// Number of replicas [default: $DROW_REPLICAS or 1].
    #[arg(long)]
    replicas: Option<usize>,
}

fn run(args: Args) -> anyhow::Result<()> {
    let shard = match args.replicas {
        Some(k) => Shard::new(args.replica.unwrap_or(0), k)?,
        None => Shard::from_env()?,
    };
    let path = resolve_model_path(&args.model);
    let mut model = DrowModel::load(&path, &RuntimeOptions { threads: args.threads, device: args.device, ..Default::default() })?;
    let node = StageNode::new(Stage::InferenceWorker, &args.stage.prefix, args.stage.transport()?)?;
    let mut input = node.input::<Cutouts>()?;
    let mut output = node.output::<Predictions>(768 * 6)?;
    tracing::info!(
        "{} -> {} ({} mode), model {} (T={}, {:?} fusion) on {:?}, {} thread(s), replica {} of {}",
        input.name(),
        output.name(),
        args.stage.mode,
        path.display(),
        model.meta().cutout.time_steps,
        model.meta().fusion,
        args.device,
        args.threads,
        shard.replica,
        shard.replicas
    );
    let summary = drow::stages::inference::run(&mut input, &mut output, &mut model, shard, args.stage.mode)?;
    drow::logging::print_line(&summary.to_string());
    Ok(())
}

fn main() -> ExitCode {
    drow::logging::init();
    drow::logging::exit("inference-worker", run(Args::parse()))
}
