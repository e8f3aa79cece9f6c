//! `drow tune-voting`: tunes a model's voting parameters on validation data (the paper's
//! hyperparameter search of the vote aggregation, see `drow_runtime::tune`) and writes them into the
//! model's `drow` metadata.

use anyhow::Context;
use drow_core::model::METADATA_KEY;
use drow_core::voting::VotingParams;
use drow_io::onnx_props::{read_drow_metadata, rewrite_metadata};
use super::model_out::ModelOut;
use super::tune_inputs::{predict, Loaded, TuneInputs};
use drow_runtime::detector::Detector;
use drow_runtime::model::DrowModel;
use drow_runtime::tune::{tune, Objective, SearchOptions, Trial};
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    inputs: TuneInputs,
    /// Parameter sets to try after the model's own.
    #[arg(long, default_value_t = 200)]
    trials: usize,
    /// Seed of the search (same seed and data: same result).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// What the search maximises: the per-class AUCs plus the class-agnostic AUC, or the
    /// per-class AUCs alone (the paper's objective, blind to a class weight that ruins the
    /// ranking across classes).
    #[arg(long, value_enum, default_value_t = Objective::PerClassAndAgnostic)]
    objective: Objective,
    /// Matching radius of the objective, metres.
    #[arg(long, default_value_t = 0.5)]
    radius: f64,
    /// Share of the trials spent on random search before local refinement.
    #[arg(long, default_value_t = 0.5)]
    random_fraction: f64,
    #[command(flatten)]
    write: ModelOut,
    /// Start from these voting parameters (TOML) instead of the model's own.
    #[arg(long, value_name = "FILE")]
    voting: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let model_path = args.inputs.model_path();
    // Fail on unwritable targets before minutes of search.
    args.write.check()?;
    let Loaded { sequences, model, threads, opts } = args.inputs.load()?;
    let start_params = match &args.voting {
        Some(path) => VotingParams::load(path)?,
        None => model.meta().voting.clone(),
    };
    let mut detector = Detector::new(model, Some(start_params.clone()))?;

    let cache = predict("tune-voting", &mut detector, &sequences)?;
    let search = SearchOptions {
        trials: args.trials,
        seed: args.seed,
        objective: args.objective,
        radius: args.radius,
        random_fraction: args.random_fraction,
        threads,
        ..Default::default()
    };
    let clock = Instant::now();
    let outcome = tune(&cache, &start_params, &search, |n, trial: &Trial, improved| {
        if improved {
            eprintln!("  trial {n}/{}: {}", search.trials, trial.score.summary());
        }
    })?;
    let secs = clock.elapsed().as_secs_f64();
    println!(
        "searched {} trials in {secs:.1} s (seed {}, objective {}, radius {} m)",
        outcome.trials,
        args.seed,
        args.objective.name(),
        args.radius
    );
    println!("before: {}", outcome.start.score.summary());
    println!("after:  {}", outcome.best.score.summary());
    println!("tuned voting parameters: {}", outcome.best.params.to_json());
    for (label, trial) in [("before", &outcome.start), ("after", &outcome.best)] {
        let report = cache.report(&trial.params, &[args.radius, 0.3], threads)?;
        println!("--- {label} ---\n{}", report.table());
    }

    let tuning = serde_json::json!({
        "data": args.inputs.data_names(),
        "labelled_frames": cache.len(),
        "trials": outcome.trials,
        "seed": args.seed,
        "radius": args.radius,
        "objective": args.objective.name(),
        "before": outcome.start.score.to_json(),
        "after": outcome.best.score.to_json(),
        "wall_s": secs,
    });
    let targets = args.write.targets(&model_path);
    if targets.is_empty() {
        println!("(no --out or --in-place: nothing written)");
        return Ok(());
    }
    for (source, dest) in targets {
        let meta = read_drow_metadata(&source)?;
        let text = with_voting(&meta, &outcome.best.params, &tuning).with_context(|| format!("metadata of {}", source.display()))?;
        rewrite_metadata(&source, &dest, METADATA_KEY, Some(&text))?;
        // The written file must load and carry exactly the tuned parameters.
        let written = DrowModel::load(&dest, &opts)?;
        anyhow::ensure!(
            same_params(&written.meta().voting, &outcome.best.params),
            "{}: voting parameters did not round-trip (wrote {}, read back {})",
            dest.display(),
            outcome.best.params.to_json(),
            written.meta().voting.to_json()
        );
        println!("wrote {}", dest.display());
    }
    Ok(())
}

/// Equal up to the last bits a decimal JSON float may lose (serde_json parses fast, not
/// always to the nearest double).
fn same_params(a: &VotingParams, b: &VotingParams) -> bool {
    let close = |x: f64, y: f64| (x - y).abs() <= 1e-12 * x.abs().max(y.abs()).max(1.0);
    let all_close = |x: &[f64], y: &[f64]| x.iter().zip(y).all(|(&x, &y)| close(x, y));
    a.blur_win == b.blur_win
        && a.mode == b.mode
        && all_close(
            &[a.blur_sigma, a.bin_size, a.vote_collect_radius, a.min_thresh, a.split_nms_radius],
            &[b.blur_sigma, b.bin_size, b.vote_collect_radius, b.min_thresh, b.split_nms_radius],
        )
        && all_close(&a.class_weights, &b.class_weights)
        && all_close(&a.x_range, &b.x_range)
        && all_close(&a.y_range, &b.y_range)
}

/// `meta` with its `voting` replaced and the search recorded under `metrics.voting_tuning`;
/// every other field is kept.
fn with_voting(meta: &str, params: &VotingParams, tuning: &serde_json::Value) -> anyhow::Result<String> {
    let mut value: serde_json::Value = serde_json::from_str(meta).context("'drow' metadata is not JSON")?;
    let obj = value.as_object_mut().context("'drow' metadata is not a JSON object")?;
    obj.insert("voting".into(), serde_json::to_value(params)?);
    let metrics = obj.entry("metrics").or_insert_with(|| serde_json::json!({}));
    if !metrics.is_object() {
        *metrics = serde_json::json!({});
    }
    metrics.as_object_mut().expect("made an object").insert("voting_tuning".into(), tuning.clone());
    Ok(serde_json::to_string(&value)?)
}
