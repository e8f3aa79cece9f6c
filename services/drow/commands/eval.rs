//! `drow eval`: scores a detections file against the labelled frames of DROW sequences —
//! per-class and class-agnostic precision-recall, AUC, peak-F1 and EER (the paper's protocol) —
//! or, with `--tracks`, a tracks file against their identities: CLEAR-MOT, IDF1 and HOTA
//! (TrackEval's definitions, `drow_core::eval::mot`).

use anyhow::Context;
use drow_core::dataset::{Class, Sequence};
use drow_core::eval::mot::{labelled_frames, mot_metrics_of_sequences, MotFrame};
use drow_core::adapt::AdaptParams;
use drow_core::eval::{evaluate, hot_spots_table, leave_out_unlabelled_movers, Region, MOVER_MAX_TENTHS};
use drow_core::sensor::SensorProfile;
use drow_plot::eval_plot::plot_pr;
use drow_core::track::TrackRecord;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["detections", "tracks"])))]
pub struct Args {
    /// Sequences to score against: prefixes (`DIR/NAME`), `.csv` files or dataset directories.
    #[arg(long, required = true, num_args = 1..)]
    data: Vec<PathBuf>,
    /// Detections as JSON lines (`{"sequence","seq","x","y","probs"}`), e.g. from `drow detect`,
    /// or a `drow record` recording (`.mcap`: its detection records, by seq).
    #[arg(long)]
    detections: Option<PathBuf>,
    /// With a recording: the sequence its detections belong to [default: the one --data
    /// sequence].
    #[arg(long)]
    sequence_name: Option<String>,
    /// With a recording of several scanners: the one to score.
    #[arg(long)]
    prefix: Option<String>,
    /// Tracks as JSON lines (`drow track --out`): scored by CLEAR-MOT (MOTA, MOTP, identity
    /// switches, false positives, misses), IDF1 and HOTA (DetA, AssA, LocA) against the
    /// identities of `drow sim`'s ground truth (`NAME.ids.jsonl`), on the labelled frames;
    /// confirmed tracks only. TrackEval's definitions, similarity max(0, 1 - d / (2 radius)).
    #[arg(long, conflicts_with_all = ["plot", "curves", "region", "hot_spots", "unlabelled_movers"])]
    tracks: Option<PathBuf>,
    /// With `--tracks`: write the inputs of the matching as JSON, for an independent
    /// implementation (TrackEval) to recompute the metrics from: per radius and class (and
    /// class-agnostic), per sequence, per labelled frame the truths' and tracks' ids and
    /// positions (DROW frame, metres).
    #[arg(long, value_name = "FILE.json", requires = "tracks")]
    export_frames: Option<PathBuf>,
    /// With `--tracks`: score only the confirmed tracks whose score (support and motion) reaches
    /// this, the tracker's counterpart of a detection threshold.
    #[arg(long, value_name = "S", default_value_t = 0.0, requires = "tracks")]
    min_score: f64,
    /// Matching radius in metres; repeat (or separate with commas) for several.
    #[arg(long, default_values_t = [0.5], value_delimiter = ',')]
    radius: Vec<f64>,
    /// Write the precision-recall figure (PNG).
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Write every curve point as CSV (`radius,class,rank,threshold,recall,precision`).
    #[arg(long)]
    curves: Option<PathBuf>,
    /// Write the metrics as JSON (fractions; `null` where undefined).
    #[arg(long)]
    json: Option<PathBuf>,
    /// Sensor geometry for sequences without a `.sensor.json` (built-in name or TOML file).
    #[arg(long)]
    sensor: Option<String>,
    /// Score only inside this box of the sensor frame (`XMIN,XMAX,YMIN,YMAX`, metres, x right,
    /// y forward), for recordings labelled in one region only: labels and detections outside
    /// it are left out.
    #[arg(long, allow_hyphen_values = true)]
    region: Option<String>,
    /// For recordings that label only some of the people (the Leigh files: only those in one
    /// region were extracted): leave out, neither true nor false, each detection on a labelled
    /// frame that is farther than 1 m (or twice the largest --radius) from every label and stands
    /// on returns whose spots were occupied in at most 3 of the recording's 10 equal parts —
    /// something that came and went, a person nobody labelled. Detections on walls, furniture
    /// and whatever else stays (a dark wall too) still count. The evidence is the scans
    /// (odometry-corrected), not a model.
    #[arg(long)]
    unlabelled_movers: bool,
    /// Also list where the false positives at each class's peak-F1 threshold are, counted in
    /// squares of this size (metres): a few full cells are static clutter taken for people.
    /// The table shows the fullest 8 per class; `--json` gets them all.
    #[arg(long, value_name = "CELL_M", allow_hyphen_values = true)]
    hot_spots: Option<f64>,
    /// Store each class's peak-F1 threshold at the first `--radius` in this model's metadata as
    /// its operating thresholds (the detections must be that model's, on validation data):
    /// the voting publisher flags the detections that reach them, and the demo and the
    /// consumers show those by default.
    #[arg(long, value_name = "M.onnx", conflicts_with = "region")]
    write_thresholds: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let sensor = a.sensor.as_deref().map(SensorProfile::load).transpose()?;
    let mut sequences = drow_core::dataset::load_sequences(&a.data, sensor.as_ref())?;
    let Some(detections_path) = &a.detections else {
        let path = a.tracks.as_ref().expect("clap requires --detections or --tracks");
        anyhow::ensure!((0.0..=1.0).contains(&a.min_score), "--min-score {}: need a score in [0, 1]", a.min_score);
        return score_tracks(&sequences, path, a.min_score, &a.radius, a.json.as_deref(), a.export_frames.as_deref());
    };
    let mut detections = if detections_path.extension().is_some_and(|e| e == "mcap") {
        recorded_detections(detections_path, &sequences, a.sequence_name.as_deref(), a.prefix.as_deref())?
    } else {
        anyhow::ensure!(a.sequence_name.is_none() && a.prefix.is_none(), "--sequence-name and --prefix apply to a recording (--detections RUN.mcap)");
        drow_core::detections::read_jsonl(detections_path)?
    };
    if let Some(text) = &a.region {
        let region = Region::parse(text)?;
        let (labels, dets) = region.restrict(&mut sequences, &mut detections);
        println!("region x {:?} y {:?} m: left out {labels} labels and {dets} detections outside it", region.x, region.y);
    }
    if a.unlabelled_movers {
        let margin = a.radius.iter().fold(1.0f64, |m, r| m.max(2.0 * r));
        let n = leave_out_unlabelled_movers(&sequences, &mut detections, margin, AdaptParams::default().cell_m);
        println!("unlabelled movers: left out {n} detections farther than {margin} m from every label, on returns whose spots were occupied in at most {MOVER_MAX_TENTHS} of the recording's 10 parts");
    }
    let report = evaluate(&sequences, &detections, &a.radius).with_context(|| format!("scoring {}", detections_path.display()))?;
    print!("{}", report.table());
    let hot_spots = a.hot_spots.map(|cell| report.hot_spots(cell).map(|spots| (cell, spots))).transpose()?;
    if let Some((cell, spots)) = &hot_spots {
        print!("{}", hot_spots_table(spots, *cell, 8));
    }
    if let Some(path) = &a.curves {
        let file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
        report.write_csv(std::io::BufWriter::new(file)).with_context(|| format!("writing {}", path.display()))?;
        tracing::info!("wrote {}", path.display());
    }
    if let Some(path) = &a.json {
        let mut json = report.to_json();
        if let Some((cell, spots)) = &hot_spots {
            json["hot_spots"] = serde_json::json!({"cell_m": cell, "scopes": spots});
        }
        let text = serde_json::to_string_pretty(&json)? + "\n";
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
        tracing::info!("wrote {}", path.display());
    }
    if let Some(path) = &a.plot {
        plot_pr(&report, path)?;
        tracing::info!("wrote {}", path.display());
    }
    if let Some(model) = &a.write_thresholds {
        write_thresholds(&report, &sequences, a.radius[0], model)?;
    }
    Ok(())
}

/// The detection records of a `drow record` recording as detections of `sequence_name` (or of
/// the one sequence scored).
fn recorded_detections(path: &Path, sequences: &[Sequence], sequence_name: Option<&str>, prefix: Option<&str>) -> anyhow::Result<Vec<drow_core::detections::Detection>> {
    let name = match (sequence_name, sequences) {
        (Some(n), _) => n.to_string(),
        (None, [one]) => one.name.clone(),
        (None, _) => anyhow::bail!("{}: a recording names no sequence: with {} --data sequences, say which with --sequence-name", path.display(), sequences.len()),
    };
    let (prefix, records, stopped) = drow_io::recording::read_detections(path, prefix)?;
    if let Some(why) = stopped {
        eprintln!("drow eval: warning: {why}; scoring the frames before it");
    }
    let detections: Vec<_> = records.iter().flat_map(|r| r.detections.iter().map(|d| d.to_detection(&name, r.frame.seq))).collect();
    println!("{}: {} frames of drow/{prefix} as sequence {name}: {} detections", path.display(), records.len(), detections.len());
    Ok(detections)
}

/// `--write-thresholds`: each class's peak-F1 threshold into the model's metadata.
fn write_thresholds(report: &drow_core::eval::EvalReport, sequences: &[Sequence], radius: f64, model: &Path) -> anyhow::Result<()> {
    let mut chosen = [0.0; 3];
    for (class, found) in report.peak_f1_thresholds(radius) {
        let (threshold, f1) =
            found.with_context(|| format!("--write-thresholds: no {} labels were matched at {radius} m, so it has no peak-F1 threshold", class.name()))?;
        println!("operating threshold {:<10} {threshold:.3} (peak F1 {:.1} at {radius} m)", class.name(), 100.0 * f1);
        chosen[class.index() - 1] = threshold;
    }
    let names: Vec<&str> = sequences.iter().map(|s| s.name.as_str()).collect();
    let thresholds = drow_core::model::OperatingThresholds {
        wheelchair: chosen[0],
        walker: chosen[1],
        person: chosen[2],
        chosen_by: format!("peak-F1 at {radius} m"),
        chosen_on: format!("{} sequences: {}", names.len(), names.join(", ")),
    };
    let value = serde_json::to_value(&thresholds)?;
    drow_io::onnx_props::edit_drow_metadata(model, model, |meta| {
        meta.insert("thresholds".into(), value);
    })?;
    println!("wrote the operating thresholds into {}", model.display());
    Ok(())
}

/// `--tracks`: CLEAR-MOT, IDF1 and HOTA per class and class-agnostic, per radius; `export`
/// gets the frames they were computed from.
fn score_tracks(sequences: &[Sequence], path: &Path, min_score: f64, radii: &[f64], json: Option<&Path>, export: Option<&Path>) -> anyhow::Result<()> {
    let mut records: Vec<TrackRecord> = drow_core::detections::read_json_lines(path, "track", |_| Ok(()))?;
    records.retain(|t| t.score >= min_score);
    let mut identities = Vec::new();
    for seq in sequences {
        let ids = seq.identities()?.with_context(|| {
            format!("{}: no identities ({}.ids.jsonl): tracking metrics need drow sim's ground truth", seq.name, seq.prefix.display())
        })?;
        identities.push(ids);
    }
    let scopes: [(&str, Option<Class>); 4] =
        [("wheelchair", Some(Class::Wheelchair)), ("walker", Some(Class::Walker)), ("person", Some(Class::Person)), ("agnostic", None)];
    let (mut results, mut exported) = (Vec::new(), Vec::new());
    for &radius in radii {
        println!("radius {radius} m");
        println!(
            "{:<11} {:>7} {:>7} {:>8} {:>6} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7}",
            "class", "truths", "MOTA", "MOTP(m)", "IDSW", "FP", "FN", "IDF1", "HOTA", "DetA", "AssA", "LocA"
        );
        for (name, class) in scopes {
            // Each sequence on its own: identities never pair across sequences.
            let frames: Vec<Vec<MotFrame>> = sequences
                .iter()
                .zip(&identities)
                .map(|(seq, ids)| {
                    let mine: Vec<&TrackRecord> = records.iter().filter(|r| r.sequence == seq.name).collect();
                    labelled_frames(seq, ids, &mine, class)
                })
                .collect();
            let m = mot_metrics_of_sequences(&frames, radius);
            let pct = |v: f64| if v.is_nan() { "-".to_string() } else { format!("{:.1}", 100.0 * v) };
            let motp = if m.motp_m.is_nan() { "-".to_string() } else { format!("{:.3}", m.motp_m) };
            println!(
                "{name:<11} {:>7} {:>7} {motp:>8} {:>6} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7}",
                m.truths,
                pct(m.mota),
                m.id_switches,
                m.false_positives,
                m.misses,
                pct(m.idf1),
                pct(m.hota),
                pct(m.deta),
                pct(m.assa),
                pct(m.loca)
            );
            results.push(serde_json::json!({"radius": radius, "class": name, "metrics": m}));
            if export.is_some() {
                let sequences: Vec<serde_json::Value> = sequences.iter().zip(&frames).map(|(seq, frames)| export_sequence(seq, frames)).collect();
                exported.push(serde_json::json!({"radius": radius, "class": name, "sequences": sequences}));
            }
        }
    }
    if let Some(path) = json {
        std::fs::write(path, serde_json::to_string_pretty(&results)? + "\n").with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = export {
        let doc = serde_json::json!({
            "similarity": "max(0, 1 - d / (2 radius)), d the Euclidean distance (m): TrackEval's euclidean similarity with zero_distance = 2 radius",
            "threshold": drow_core::eval::mot::THRESHOLD,
            "evaluations": exported,
        });
        std::fs::write(path, serde_json::to_string(&doc)? + "\n").with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// One sequence's frames for `--export-frames`: the labelled frames' `seq`s, in order, with
/// their truths' and tracks' ids and positions.
fn export_sequence(seq: &Sequence, frames: &[MotFrame]) -> serde_json::Value {
    let frames: Vec<serde_json::Value> = seq
        .labels
        .keys()
        .zip(frames)
        .map(|(s, f)| {
            serde_json::json!({
                "seq": s,
                "gt_ids": f.truth.iter().map(|t| t.0).collect::<Vec<_>>(),
                "gt": f.truth.iter().map(|t| t.1).collect::<Vec<_>>(),
                "tracker_ids": f.tracks.iter().map(|t| t.0).collect::<Vec<_>>(),
                "tracker": f.tracks.iter().map(|t| t.1).collect::<Vec<_>>(),
            })
        })
        .collect();
    serde_json::json!({"sequence": seq.name, "frames": frames})
}
