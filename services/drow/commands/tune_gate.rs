//! `drow tune-gate`: chooses a model's beam gate ([`drow_core::gate`]) on validation data and
//! writes it into the model's `drow` metadata.
//!
//! The network runs once, ungated, on every labelled frame; each candidate step then only
//! replaces the outputs of the beams it would not pass ([`FrameCache::gated`], exactly what the
//! gated model computes) and votes and scores. The chosen step is the largest whose AUCs (every
//! class with labels, and class-agnostic) each stay within `--max-loss` points of the ungated
//! model's: the one that saves the most work at the quality asked for.
//!
//! With `--screen M[,M2...]` the candidates are screening networks instead ([`ScreenSpec`]):
//! each screen runs once on the same frames, and each `--min-foreground` threshold gives the
//! beams it does not pass its outputs ([`FrameCache::screened`]); the chosen screen and
//! threshold are written as the model's `screen` (no beam gate). A screen costs time of its
//! own, so candidates are ranked by their estimated time, the screen's plus the model's on
//! the share it passes, from how long each network took on these frames here.

use anyhow::{bail, Context};
use drow_core::gate::{BeamGate, ScreenSpec};
use drow_core::model::resolve_model_path;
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
    /// Screening networks to tune instead of a gate: model files or shipped names, each run
    /// on the beams first; the candidates are each one's `--min-foreground` thresholds (the
    /// model itself runs once for all of them).
    #[arg(long, value_name = "M.onnx", num_args = 1.., value_delimiter = ',')]
    screen: Vec<String>,
    /// Candidate thresholds on the screen's foreground probability at which a beam goes on
    /// to the model's own network (with --screen).
    #[arg(long, value_name = "P", num_args = 1.., value_delimiter = ',', default_values_t = [0.01f32, 0.02, 0.05, 0.1, 0.2, 0.3])]
    min_foreground: Vec<f32>,
    /// Most AUC points (per class with labels, and class-agnostic) the gate may cost.
    #[arg(long, default_value_t = 0.5)]
    max_loss: f64,
    /// Matching radius, metres.
    #[arg(long, default_value_t = 0.5)]
    radius: f64,
    #[command(flatten)]
    write: ModelOut,
}

/// What a candidate decides by.
#[derive(Clone)]
enum Choice {
    Gate(BeamGate),
    Screen(ScreenSpec),
}

impl Choice {
    fn describe(&self) -> String {
        match self {
            Choice::Gate(g) => format!("stride {}, step {} m, width {} m", g.stride, g.min_step_m, g.max_width_m),
            Choice::Screen(s) => format!("screen {} at foreground {}", s.model, s.min_foreground),
        }
    }
}

/// One candidate's figures.
struct Candidate {
    choice: Choice,
    share: f64,
    /// Estimated time per scan against the model's on every beam (a gate's own cost is
    /// next to nothing).
    time: f64,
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
    // The screens and their thresholds, checked as the runtime will use them.
    let mut screens = Vec::new();
    for name in &args.screen {
        let specs: Vec<ScreenSpec> = args.min_foreground.iter().map(|&min_foreground| ScreenSpec { model: name.clone(), min_foreground }).collect();
        for s in &specs {
            s.validate().map_err(|e| anyhow::anyhow!("--min-foreground: {e}"))?;
        }
        model.set_screen(specs.first().cloned())?;
        screens.push((DrowModel::load(&resolve_model_path(name), &opts)?, specs));
    }
    model.set_gate(None)?;
    model.set_screen(None)?;
    let mut detector = Detector::new(model, None)?;
    let voting = detector.voting().clone();

    let clock = std::time::Instant::now();
    let cache = predict("tune-gate", &mut detector, &sequences)?;
    let model_s = clock.elapsed().as_secs_f64().max(1e-9);
    if cache.is_empty() {
        bail!("no labelled frames in {}", args.inputs.data_names().join(", "));
    }
    let base = cache.score(&voting, Objective::PerClassAndAgnostic, args.radius, threads)?;
    println!(
        "{:.1}% of the beams vote (foreground above the voting's min_thresh {}): what a gate that loses nothing must pass at least",
        100.0 * cache.voting_share(&voting),
        voting.min_thresh
    );
    let mut candidates = Vec::new();
    let mut row = |choice: Choice, share: f64, time: f64, score: Score, label: String| {
        println!("{label} {:>10.1}% {:>9.1}%  {} (worst loss {:.2})", 100.0 * share, 100.0 * time, score.summary(), worst_loss(&score, &base));
        candidates.push(Candidate { choice, share, time, score });
    };
    if screens.is_empty() {
        println!("{:>6} {:>8} {:>8} {:>11} {:>10}  AUC at {} m", "stride", "step m", "width m", "evaluated", "time", args.radius);
        println!("{:>6} {:>8} {:>8} {:>10.1}% {:>9.1}%  {}", "", "off", "", 100.0, 100.0, base.summary());
        for gate in gates {
            let (gated, share) = cache.gated(&gate);
            let score = gated.score(&voting.for_stride(gate.stride), Objective::PerClassAndAgnostic, args.radius, threads)?;
            let label = format!("{:>6} {:>8.3} {:>8.2}", gate.stride, gate.min_step_m, gate.max_width_m);
            row(Choice::Gate(gate), share, share, score, label);
        }
    }
    for (mut screen, specs) in screens {
        screen.set_gate(None)?;
        let name = screen.path().display().to_string();
        let mut screen_detector = Detector::new(screen, None)?;
        let clock = std::time::Instant::now();
        let screen_cache = predict(&format!("tune-gate (screen {name})"), &mut screen_detector, &sequences)?;
        let screen_time = clock.elapsed().as_secs_f64() / model_s;
        println!("screen {name} (its own time {:.1}% of the model's):", 100.0 * screen_time);
        println!("{:>15} {:>11} {:>10}  AUC at {} m", "min foreground", "evaluated", "time", args.radius);
        println!("{:>15} {:>10.1}% {:>9.1}%  {}", "off", 100.0, 100.0, base.summary());
        for spec in specs {
            let (screened, share) = cache.screened(&screen_cache, &spec)?;
            let score = screened.score(&voting, Objective::PerClassAndAgnostic, args.radius, threads)?;
            let label = format!("{:>15.3}", spec.min_foreground);
            row(Choice::Screen(spec), share, screen_time + share, score, label);
        }
    }
    let chosen = candidates.iter().filter(|c| worst_loss(&c.score, &base) <= args.max_loss).min_by(|a, b| a.time.total_cmp(&b.time));
    let Some(chosen) = chosen else {
        println!("no candidate keeps every AUC within {} points: the model keeps evaluating every beam", args.max_loss);
        return Ok(());
    };
    println!(
        "chosen: {}, {:.1}% of the beams evaluated, an estimated {:.1}% of the time, worst AUC loss {:.2} points (allowed {})",
        chosen.choice.describe(),
        100.0 * chosen.share,
        100.0 * chosen.time,
        worst_loss(&chosen.score, &base),
        args.max_loss
    );
    let targets = args.write.targets(&model_path);
    if targets.is_empty() {
        println!("(no --out or --in-place: nothing written)");
        return Ok(());
    }
    let tuning = serde_json::json!({
        "data": args.inputs.data_names(),
        "labelled_frames": cache.len(),
        "radius": args.radius,
        "max_loss_points": args.max_loss,
        "evaluated_share": chosen.share,
        "estimated_time_share": chosen.time,
        "ungated": base.to_json(),
        "gated": chosen.score.to_json(),
    });
    for (source, dest) in targets {
        // A screen is named beside the written model where it lies there, else by its full path.
        let choice = match &chosen.choice {
            Choice::Screen(spec) => Choice::Screen(ScreenSpec { model: screen_beside(&resolve_model_path(&spec.model), &dest)?, ..spec.clone() }),
            gate => gate.clone(),
        };
        edit_drow_metadata(&source, &dest, |meta| {
            match &choice {
                // What was measured is written: the gate alone, or the screen alone.
                Choice::Gate(g) => {
                    meta.remove("screen");
                    meta.insert("gate".into(), serde_json::to_value(g).expect("a gate serialises"));
                }
                Choice::Screen(s) => {
                    meta.remove("gate");
                    meta.insert("screen".into(), serde_json::to_value(s).expect("a screen serialises"));
                }
            }
            let metrics = meta.entry("metrics").or_insert_with(|| serde_json::json!({}));
            if !metrics.is_object() {
                *metrics = serde_json::json!({});
            }
            metrics.as_object_mut().expect("made an object").insert("gate_tuning".into(), tuning.clone());
        })
        .with_context(|| format!("writing the {} into {}", if matches!(choice, Choice::Gate(_)) { "gate" } else { "screen" }, dest.display()))?;
        let written = DrowModel::load(&dest, &opts)?;
        let round_trip = match &choice {
            Choice::Gate(g) => written.gate() == Some(g),
            Choice::Screen(s) => written.screen().is_some_and(|(_, w)| w.min_foreground == s.min_foreground),
        };
        anyhow::ensure!(round_trip, "{}: the {} did not round-trip", dest.display(), chosen.choice.describe());
        println!("wrote {}", dest.display());
    }
    Ok(())
}

/// How a model written to `dest` names its screen at `screen`: the file name where both lie in
/// one directory, else the screen's full path.
fn screen_beside(screen: &std::path::Path, dest: &std::path::Path) -> anyhow::Result<String> {
    let full = screen.canonicalize().with_context(|| format!("the screen {}", screen.display()))?;
    let dir = dest.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
    let same = dir.canonicalize().ok().is_some_and(|d| full.parent() == Some(d.as_path()));
    Ok(if same { full.file_name().expect("a file").to_string_lossy().into_owned() } else { full.display().to_string() })
}
