//! `cutout-builder`: the second DROW service. Subscribes to `drow/<prefix>/scans`, keeps the
//! last T scans and their odometry, and publishes each frame's temporal cutouts on
//! `drow/<prefix>/cutouts`, written straight into shared memory (see `drow::stages::cutouts`).
//!
//! `cutout-builder --prefix front --model models/drow3-t1.onnx`
//!
//! The cutout parameters come from the model's metadata (read once at start); an explicit
//! `--cutout-config` that disagrees with them is refused. Exits on SIGINT/SIGTERM (or at the end
//! of a lossless replay), printing a one-line summary.

use clap::Parser;
use drow::contract::{Cutouts, Scans, Stage};
use drow::cutout::CutoutParams;
use drow::model::{resolve_model_path, DrowModel};
use drow::runtime::RuntimeOptions;
use drow::stages::StageArgs;
use drow::transport::StageNode;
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

fn run(args: Args) -> anyhow::Result<()> {
    let path = resolve_model_path(&args.model);
    let params = {
        let model = DrowModel::load(&path, &RuntimeOptions { threads: 1, ..Default::default() })?;
        if let Some(file) = &args.cutout_config {
            model.meta().check_cutouts(&CutoutParams::load(file)?, &path)?;
        }
        model.meta().cutout.clone()
    };
    let node = StageNode::new(Stage::CutoutBuilder, &args.stage.prefix, args.stage.transport()?)?;
    let mut input = node.input::<Scans>()?;
    let mut output = node.output::<Cutouts>(params.len(768))?;
    tracing::info!("{} -> {} ({} mode), cutouts {}", input.name(), output.name(), args.stage.mode, params.to_json());
    let summary = drow::stages::cutouts::run(&mut input, &mut output, &params, args.stage.mode)?;
    drow::logging::print_line(&summary.to_string());
    Ok(())
}

fn main() -> ExitCode {
    drow::logging::init();
    drow::logging::exit("cutout-builder", run(Args::parse()))
}
