//! `cutout-builder`: the second DROW service. Subscribes to `drow/<prefix>/scans`, keeps the
//! last T scans and their odometry, and publishes each frame's temporal cutouts on
//! `drow/<prefix>/cutouts`, written straight into shared memory (see `drow_service::stages::cutouts`).
//!
//! `cutout-builder --prefix front --model models/drow3-t1.onnx`
//!
//! The cutout parameters come from the model's metadata (read once at start); an explicit
//! `--cutout-config` that disagrees with them is refused. Exits on SIGINT/SIGTERM (or at the end
//! of a lossless replay), printing a one-line summary.

use clap::Parser;
use drow_core::cutout::CutoutParams;
use drow_core::model::resolve_model_path;
use drow_io::onnx_props::read_model_meta;
use drow_ipc::contract::{Cutouts, Scans, Stage};
use drow_ipc::transport::StageNode;
use drow_service::stages::StageArgs;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "cutout-builder", version, about = "Turn drow/<prefix>/scans into temporal cutouts on drow/<prefix>/cutouts")]
struct Args {
    #[command(flatten)]
    stage: StageArgs,
    /// The model the cutouts are for (.onnx, or a shipped model's name): its metadata gives
    /// the cutout parameters.
    #[arg(long, value_name = "M.onnx")]
    model: String,
    /// Cutout parameters (TOML) to insist on; refused unless they equal the model's.
    #[arg(long, value_name = "FILE")]
    cutout_config: Option<PathBuf>,
}

/// Reads the model's cutout parameters and opens the ports; returns the loop.
fn setup(args: Args) -> anyhow::Result<impl FnOnce() -> anyhow::Result<()>> {
    let path = resolve_model_path(&args.model);
    // The metadata alone, read without ONNX Runtime: this service never runs the network.
    let meta = read_model_meta(&path)?;
    if let Some(file) = &args.cutout_config {
        meta.check_cutouts(&CutoutParams::load(file)?, &path)?;
    }
    let params = meta.cutout;
    let node = StageNode::new(Stage::CutoutBuilder, &args.stage.prefix, args.stage.transport()?)?;
    let mut input = node.input::<Scans>()?;
    let mut output = node.output::<Cutouts>(params.len(768))?;
    tracing::info!("{} -> {} ({} mode), cutouts {}", input.name(), output.name(), args.stage.mode, params.to_json());
    Ok(move || {
        let _node = node;
        let summary = drow_service::stages::cutouts::run(&mut input, &mut output, &params, args.stage.mode)?;
        drow_ipc::logging::print_line(&summary.to_string());
        Ok(())
    })
}

fn main() -> ExitCode {
    drow_ipc::logging::init();
    let args = Args::parse();
    drow_ipc::logging::run_service("cutout-builder", || setup(args))
}
