//! `drow tune-gate`: chooses a model's beam gate ([`drow_core::gate`]) on validation data and
//! writes it into the model's `drow` metadata.
//!
//! The network runs once, ungated, on every labelled frame; each candidate step then only
//! replaces the outputs of the beams it would not pass ([`FrameCache::gated`], exactly what the
//! gated model computes) and votes and scores. The chosen step is the largest whose AUCs (every
//! class with labels, and class-agnostic) each stay within `--max-loss` points of the ungated
//! model's: the one that saves the most work at the quality asked for.

use anyhow::{bail, Context};
use drow_core::gate::BeamGate;
use drow_io::onnx_props::edit_drow_metadata;
use super::model_out::ModelOut;
use super::tune_inputs::{predict, Loaded, TuneInputs};
use drow_runtime::detector::Detector;
use drow_runtime::model::DrowModel;
use drow_runtime::tune::{Objective, Score};

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    inputs: TuneInputs,
    /// Candidate depth steps that end a surface, metres.
    #[arg(long, value_name = "M", num_args = 1.., value_delimiter = ',', default_values_t = [0.05f32, 0.1, 0.2, 0.3])]
    steps: Vec<f32>,
    /// Candidate widths: beams on surfaces at least this wide are not evaluated, metres.
    #[arg(long, value_name = "M", num_args = 1.., value_delimiter = ',', default_values_t = [0.4f32, 0.6, 0.8, 1.0, 1.2, 1.4])]
    widths: Vec<f32>,
    /// Candidate strides (every k-th beam).
    #[arg(long, value_name = "K", num_args = 1.., value_delimiter = ',', default_values_t = [1u32, 2])]
    strides: Vec<u32>,
    /// Most AUC points (per class with labels, and class-agnostic) the gate may cost.
    #[arg(long, default_value_t = 0.5)]
    max_loss: f64,
    /// Matching radius, metres.
    #[arg(long, default_value_t = 0.5)]
    radius: f64,
    #[command(flatten)]
    write: ModelOut,
}

/// One candidate's figures.
struct Candidate {
    gate: BeamGate,
    share: f64,
    score: Score,
}

/// The largest loss of `s` against `base` over the scores `base` has, in AUC points.
fn worst_loss(s: &Score, base: &Score) -> f64 {
    let mut worst = 100.0 * (base.agnostic.unwrap_or(0.0) - s.agnostic.unwrap_or(0.0));
    for k in 0..3 {
        if base.labels[k] > 0 {
            worst = worst.max(100.0 * (base.auc[k].unwrap_or(0.0) - s.auc[k].unwrap_or(0.0)));
        }
    }
    worst
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.max_loss.is_finite() && args.max_loss >= 0.0, "--max-loss {}: need a non-negative number of AUC points", args.max_loss);
    let model_path = args.inputs.model_path();
    args.write.check()?;
    let Loaded { sequences, mut model, threads, opts } = args.inputs.load()?;
    anyhow::ensure!(!model.has_memory(), "{}: a DR-SPAAM model keeps every beam's memory, so it runs without a beam gate: nothing to tune", model_path.display());
    let mut gates = Vec::new();
    for &stride in &args.strides {
        for &min_step_m in &args.steps {
            gates.extend(args.widths.iter().map(|&max_width_m| BeamGate { min_step_m, max_width_m, stride }));
        }
    }
    for g in &gates {
        g.validate(&model.meta().cutout).map_err(|e| anyhow::anyhow!("--steps / --widths: {e}"))?;
    }
    model.set_gate(None)?;
    let mut detector = Detector::new(model, None)?;
    let voting = detector.voting().clone();

    let cache = predict("tune-gate", &mut detector, &sequences)?;
    if cache.is_empty() {
        bail!("no labelled frames in {}", args.inputs.data_names().join(", "));
    }
    let base = cache.score(&voting, Objective::PerClassAndAgnostic, args.radius, threads)?;
    println!(
        "{:.1}% of the beams vote (foreground above the voting's min_thresh {}): what a gate that loses nothing must pass at least",
        100.0 * cache.voting_share(&voting),
        voting.min_thresh
    );
    println!("{:>6} {:>8} {:>8} {:>11}  AUC at {} m", "stride", "step m", "width m", "evaluated", args.radius);
    println!("{:>6} {:>8} {:>8} {:>10.1}%  {}", "", "off", "", 100.0, base.summary());
    let mut candidates = Vec::new();
    for gate in gates {
        let (gated, share) = cache.gated(&gate);
        let score = gated.score(&voting.for_stride(gate.stride), Objective::PerClassAndAgnostic, args.radius, threads)?;
        println!(
            "{:>6} {:>8.3} {:>8.2} {:>10.1}%  {} (worst loss {:.2})",
            gate.stride,
            gate.min_step_m,
            gate.max_width_m,
            100.0 * share,
            score.summary(),
            worst_loss(&score, &base)
        );
        candidates.push(Candidate { gate, share, score });
    }
    let chosen = candidates.iter().filter(|c| worst_loss(&c.score, &base) <= args.max_loss).min_by(|a, b| a.share.total_cmp(&b.share));
    let Some(chosen) = chosen else {
        println!("no candidate step keeps every AUC within {} points: the model keeps evaluating every beam", args.max_loss);
        return Ok(());
    };
    println!(
        "chosen: stride {}, step {} m, width {} m, {:.1}% of the beams evaluated, worst AUC loss {:.2} points (allowed {})",
        chosen.gate.stride,
        chosen.gate.min_step_m,
        chosen.gate.max_width_m,
        100.0 * chosen.share,
        worst_loss(&chosen.score, &base),
        args.max_loss
    );
    let targets = args.write.targets(&model_path);
    if targets.is_empty() {
        println!("(no --out or --in-place: nothing written)");
        return Ok(());
    }
    let gate = serde_json::to_value(&chosen.gate)?;
    let tuning = serde_json::json!({
        "data": args.inputs.data_names(),
        "labelled_frames": cache.len(),
        "radius": args.radius,
        "max_loss_points": args.max_loss,
        "evaluated_share": chosen.share,
        "ungated": base.to_json(),
        "gated": chosen.score.to_json(),
    });
    for (source, dest) in targets {
        edit_drow_metadata(&source, &dest, |meta| {
            meta.insert("gate".into(), gate.clone());
            let metrics = meta.entry("metrics").or_insert_with(|| serde_json::json!({}));
            if !metrics.is_object() {
                *metrics = serde_json::json!({});
            }
            metrics.as_object_mut().expect("made an object").insert("gate_tuning".into(), tuning.clone());
        })
        .with_context(|| format!("writing the gate into {}", dest.display()))?;
        let written = DrowModel::load(&dest, &opts)?;
        anyhow::ensure!(
            written.gate() == Some(&chosen.gate),
            "{}: the gate did not round-trip (read back {:?})",
            dest.display(),
            written.gate()
        );
        println!("wrote {}", dest.display());
    }
    Ok(())
}
