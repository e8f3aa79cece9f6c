//! `inference-worker`: the third DROW service. Runs the network (ONNX Runtime) on each frame's
//! cutouts from `drow/<prefix>/cutouts` and publishes class probabilities and votes on
//! `drow/<prefix>/predictions` (see `stage.rs`).
//!
//! `inference-worker --prefix front --model models/drow3-t1.onnx --threads 2 [--device cuda]`
//!
//! Replicas (the launcher's `replicas = K`, or `--replica R --replicas K`) share the frames by
//! `frame % K == R`. Exits on SIGINT/SIGTERM (or at the end of a lossless replay), printing a
//! one-line summary.

mod stage;

use clap::Parser;
use drow_core::model::resolve_model_path;
use drow_ipc::contract::{Cutouts, Predictions, Stage};
use drow_ipc::transport::StageNode;
use drow_runtime::model::{DrowModel, GateArgs};
use drow_runtime::runtime::{Device, RuntimeOptions};
use drow_service::stages::{Shard, StageArgs};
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
    #[command(flatten)]
    gate: GateArgs,
    /// This replica, 0-based [default: $DROW_REPLICA or 0].
    #[arg(long, requires = "replicas")]
    replica: Option<usize>,
    /// Number of replicas [default: $DROW_REPLICAS or 1].
    #[arg(long)]
    replicas: Option<usize>,
}

/// Loads the model and opens the ports; returns the loop.
fn setup(args: Args) -> anyhow::Result<impl FnOnce() -> anyhow::Result<()>> {
    let shard = match args.replicas {
        Some(k) => Shard::new(args.replica.unwrap_or(0), k)?,
        None => Shard::from_env()?,
    };
    let path = resolve_model_path(&args.model);
    let mut model = DrowModel::load(&path, &RuntimeOptions { threads: args.threads, device: args.device, ..Default::default() })?;
    args.gate.apply(&mut model)?;
    // A DR-SPAAM model's memory must see every scan in order; replicas would each see every K-th.
    anyhow::ensure!(
        !model.has_memory() || shard.replicas == 1,
        "{}: a DR-SPAAM model keeps a memory of every scan, so it runs as one inference worker, not {} replicas",
        path.display(),
        shard.replicas
    );
    let node = StageNode::new(Stage::InferenceWorker, &args.stage.prefix, args.stage.transport()?)?;
    let mut input = node.input::<Cutouts>()?;
    let mut output = node.output::<Predictions>(768 * 6)?;
    tracing::info!(
        "{} -> {} ({} mode), model {} (T={}, {:?} fusion, {}) on {:?}, {} thread(s), replica {} of {}",
        input.name(),
        output.name(),
        args.stage.mode,
        path.display(),
        model.meta().cutout.time_steps,
        model.meta().fusion,
        GateArgs::describe(&model),
        args.device,
        args.threads,
        shard.replica,
        shard.replicas
    );
    Ok(move || {
        let _node = node;
        let summary = stage::run(&mut input, &mut output, &mut model, shard, args.stage.mode)?;
        drow_ipc::logging::print_line(&summary.to_string());
        if model.gate().is_some() || model.screen().is_some() {
            let c = model.gate_count();
            drow_ipc::logging::print_line(&format!(
                "inference-worker: {}: the network evaluated {} of {} beams ({:.1}%), the screen {}",
                GateArgs::describe(&model),
                c.evaluated,
                c.beams,
                100.0 * c.share(),
                c.screened
            ));
        }
        Ok(())
    })
}

fn main() -> ExitCode {
    drow_ipc::logging::init();
    let args = Args::parse();
    drow_ipc::logging::run_service("inference-worker", || setup(args))
}
