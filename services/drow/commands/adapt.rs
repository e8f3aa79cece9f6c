//! `drow adapt`: fine-tunes a model to a site from its unlabelled recordings (and, optionally, a
//! few hand-labelled ones), with the simulator's data mixed in so that no class is forgotten.
//!
//! The steps, each the project's one implementation of it: the source model (or
//! `--mining-model`) detects on every frame (`drow detect`'s [`Detector`]), the tracker follows
//! the detections ([`track_sequence`]), [`drow_core::adapt`] turns scenery and movers into
//! pseudo-labels, the shard exporter makes the cutouts and vote targets ([`export_masked`]),
//! and the trainer
//! (`scripts/train/train.py --init`) fine-tunes and exports fp32 and int8 ONNX. Nothing of the
//! recordings is modified, and their labels, where they have any, are never read.

use anyhow::{bail, Context};
use drow_core::adapt::{pseudo_labels, AdaptParams, MinedCounts};
use drow_core::cutout::CutoutBuilder;
use drow_core::dataset::{load_sequences, with_ext, Sequence};
use drow_core::model::resolve_model_path;
use drow_core::sensor::SensorProfile;
use drow_core::track::{track_sequence, TrackerParams};
use drow_io::shards::{export_masked, Background, BackgroundMask, ExportOptions};
use drow_runtime::detector::Detector;
use drow_runtime::model::DrowModel;
use drow_runtime::runtime::RuntimeOptions;
use drow_sim::dataset::{parse_profiles, write_dataset, DatasetSpec};
use drow_sim::{LabelPolicy, WorldConfig};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    /// The fp32 model to adapt (.onnx, or a shipped model's name, e.g. drow3-lf-t5).
    #[arg(long, value_name = "M.onnx")]
    model: String,
    /// The model whose detections find the movers [default: --model]; e.g. its int8 variant,
    /// which detects about twice as fast on a CPU.
    #[arg(long, value_name = "M.onnx")]
    mining_model: Option<String>,
    /// The site's unlabelled recordings: DROW sequences or directories, ROS1 bags, rosbag2 or
    /// `drow record` MCAP files (with --topic for bags). Their labels are never read.
    #[arg(long, value_name = "RECORDING", num_args = 1.., required_unless_present_any = ["labelled", "reuse_pseudo_labels"])]
    recordings: Vec<PathBuf>,
    /// Instead of mining --recordings, take the pseudo-labels an earlier run wrote
    /// (`OUT/pseudo-labels`), e.g. to adapt a second model to the same site.
    #[arg(long, value_name = "DIR", conflicts_with = "recordings")]
    reuse_pseudo_labels: Option<PathBuf>,
    /// Hand-labelled DROW sequences of the site to fine-tune on as well.
    #[arg(long, value_name = "PREFIX_OR_DIR", num_args = 1..)]
    labelled: Vec<PathBuf>,
    /// A bag's `sensor_msgs/LaserScan` topic.
    #[arg(long)]
    topic: Option<String>,
    /// A bag's `nav_msgs/Odometry` topic [default: its first].
    #[arg(long)]
    odom_topic: Option<String>,
    /// Output directory: the adapted models, their card, the shards, the mined counts and the
    /// pseudo-labels (`pseudo-labels/`, DROW files).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Name of the adapted model [default: MODEL-adapted].
    #[arg(long)]
    name: Option<String>,
    /// A labelled simulated dataset to mix in [default: simulate --sim-frames frames of each
    /// built-in world into OUT/sim].
    #[arg(long, value_name = "DIR")]
    sim: Option<PathBuf>,
    /// Frames simulated per built-in world when --sim is not given (every 5th labelled).
    #[arg(long, default_value_t = 600)]
    sim_frames: usize,
    /// Background beams exported per labelled frame (real frames: drawn from the scenery); the
    /// default is `scripts/train_all.sh`'s, so the class mix stays the one the model learnt.
    #[arg(long, default_value_t = 200)]
    negatives_per_frame: usize,
    /// Share of those background beams drawn from leg-sized blobs (on a real frame: the scenery's
    /// table and chair legs, posts), which uniform draws pick only in proportion to the beams
    /// they cover, so the walls' beams crowd out the furniture the model mistakes for legs.
    #[arg(long, value_name = "FRACTION", default_value_t = 0.0)]
    hard_negatives: f64,
    /// Draw those hard negatives, on the recordings' frames, first from the scenery beams on which
    /// the mining model's foreground probability is at least P (the leg-sized blobs fill the rest
    /// of the share): the site's furniture that model still takes for people, whatever its
    /// shape. With an adapted model as --mining-model, a second round aimed at what the first one
    /// kept.
    #[arg(long, value_name = "P")]
    hard_negative_score: Option<f32>,
    /// With --hard-negative-score: write each of those scored hard negatives N times. On the
    /// Leigh recordings they are about 1% of the scenery beams, and uniform batches showed each
    /// less than once in a run of 2000 steps: too rarely to unlearn a mistake the simulator
    /// taught (the leg-like fragments of a dark wall).
    #[arg(long, value_name = "N", default_value_t = 1)]
    hard_negative_copies: usize,
    /// Fine-tuning steps.
    #[arg(long, default_value_t = 300)]
    steps: usize,
    /// Batch size.
    #[arg(long, default_value_t = 256)]
    batch: usize,
    /// Initial learning rate (it decays exponentially to --lr-final over the run).
    #[arg(long, default_value_t = 2e-4)]
    lr: f64,
    /// Final learning rate.
    #[arg(long, default_value_t = 1e-6)]
    lr_final: f64,
    /// Where the trainer runs.
    #[arg(long, value_enum, default_value_t = TrainDevice::Cpu)]
    device: TrainDevice,
    /// Threads of the detector and the trainer (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Pseudo-labelling parameters (TOML) [default: config/adapt.toml, embedded].
    #[arg(long, value_name = "FILE")]
    params: Option<PathBuf>,
    /// Tracker parameters (TOML) [default: config/tracker.toml, embedded].
    #[arg(long, value_name = "FILE")]
    tracker: Option<PathBuf>,
    /// Sensor profile for sequences without `.sensor.json` [default: sick-s300].
    #[arg(long, value_name = "PROFILE")]
    sensor: Option<String>,
    /// The Python with the training stack [default: $DROW_PYTHON, else the checkout's .venv].
    #[arg(long, value_name = "PYTHON")]
    python: Option<PathBuf>,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum TrainDevice {
    Cpu,
    Cuda,
}

impl TrainDevice {
    fn name(self) -> &'static str {
        match self {
            TrainDevice::Cpu => "cpu",
            TrainDevice::Cuda => "cuda",
        }
    }
}

/// The checkout this binary was built from: where the trainer and its venv live.
fn checkout() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// What was mined from one recording, as the metadata and the card record it.
#[derive(Serialize)]
struct RecordingReport {
    recording: String,
    #[serde(flatten)]
    counts: MinedCounts,
    /// Mean foreground probability of the source model on the scenery beams of the labelled
    /// frames (up to 100 of them, evenly spaced).
    scenery_foreground_before: f64,
    /// With --hard-negative-score: the scenery beams (of all labelled frames) the mining model
    /// scored at or above it, which the hard negatives are drawn from first.
    #[serde(skip_serializing_if = "Option::is_none")]
    scored_hard_beams: Option<usize>,
}

#[derive(Serialize)]
struct AdaptationRecord<'a> {
    mining_model: String,
    recordings: &'a [RecordingReport],
    labelled: Vec<String>,
    simulated: String,
    params: &'a AdaptParams,
    negatives_per_frame: usize,
    hard_negatives: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    hard_negative_score: Option<f32>,
    hard_negative_copies: usize,
    class_counts: [usize; 4],
    mining_wall_s: f64,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let started = Instant::now();
    let params = match &args.params {
        Some(file) => AdaptParams::load(file)?,
        None => AdaptParams::default(),
    };
    let tracker = match &args.tracker {
        Some(file) => TrackerParams::load(file)?,
        None => TrackerParams::default(),
    };
    let model_path = resolve_model_path(&args.model);
    let opts = RuntimeOptions { threads: args.threads, ..Default::default() };
    let mut source = DrowModel::load(&model_path, &opts)?;
    let meta = source.meta().clone();
    if let Some(q) = &meta.quantization {
        bail!("{}: a {q} model has no trainable weights; adapt its fp32 model ({}.onnx) instead", model_path.display(), meta.name);
    }
    if source.has_memory() {
        bail!("{}: adapting a DR-SPAAM model (its pseudo-labels are single beams, it trains on whole scans) is not built yet", model_path.display());
    }
    // Checked before the minutes of mining, not only when the shards are written.
    let export = ExportOptions { cutout: meta.cutout.clone(), negatives_per_frame: Some(args.negatives_per_frame), hard_negative_fraction: args.hard_negatives, given_hard_copies: args.hard_negative_copies, seed: 0, shard_size: 100_000 };
    export.validate().with_context(|| format!("--hard-negatives {} --hard-negative-copies {}", args.hard_negatives, args.hard_negative_copies))?;
    if args.hard_negative_copies != 1 && args.hard_negative_score.is_none() {
        bail!("--hard-negative-copies {} copies the beams --hard-negative-score picks, but it is not given", args.hard_negative_copies);
    }
    if let Some(p) = args.hard_negative_score {
        if !(0.0..=1.0).contains(&p) {
            bail!("--hard-negative-score {p}: a probability, in [0, 1]");
        }
        if args.hard_negatives == 0.0 {
            bail!("--hard-negative-score {p} picks where the hard negatives come from, but --hard-negatives (their share) is 0");
        }
    }
    let python = args.python.clone().or_else(|| std::env::var_os("DROW_PYTHON").map(PathBuf::from)).unwrap_or_else(|| checkout().join(".venv/bin/python"));
    let trainer = checkout().join("scripts/train/train.py");
    if !python.exists() || !trainer.exists() {
        bail!(
            "the trainer is not installed: {} or {} is missing (run scripts/setup.sh --train in the checkout, or give --python)",
            python.display(),
            trainer.display()
        );
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let name = args.name.clone().unwrap_or_else(|| format!("{}-adapted", meta.name));

    // 1. Pseudo-labels of the unlabelled recordings.
    let sensor = args.sensor.as_deref().map(SensorProfile::load).transpose()?;
    let mut sources: Vec<Sequence> = Vec::new();
    let mut masks: Vec<Option<BackgroundMask>> = Vec::new();
    let mut hard_masks: Vec<Option<BackgroundMask>> = Vec::new();
    let mut reports = Vec::new();
    let mining_path = args.mining_model.as_deref().map_or_else(|| model_path.clone(), resolve_model_path);
    let mined = match &args.reuse_pseudo_labels {
        Some(dir) => read_pseudo_labels(dir)?,
        None => {
            let mut detector = Detector::new(DrowModel::load(&mining_path, &opts)?, None)?;
            let mut mined = Vec::new();
            for seq in unlabelled(&args, sensor.as_ref())? {
                let rows: Vec<usize> = (0..seq.scans.len()).collect();
                let dets = detector.detect_rows(&seq, &rows)?;
                let (records, _) = track_sequence(&seq, &dets.iter().collect::<Vec<_>>(), &tracker)?;
                let labels = pseudo_labels(&seq, &records, &params)?;
                let seq = Sequence { labels: labels.labels, ..seq };
                let recording = seq.prefix.display().to_string();
                write_pseudo_labels(&args.out.join("pseudo-labels"), &seq, &labels.scenery, &recording, &labels.counts)?;
                mined.push(Mined { seq, scenery: labels.scenery, recording, counts: labels.counts });
            }
            mined
        }
    };
    // The mining model again, for its per-beam scores (the detector above yields detections).
    let mut scorer = match args.hard_negative_score {
        Some(p) => Some((DrowModel::load(&mining_path, &opts)?, p)),
        None => None,
    };
    for m in mined {
        let before = scenery_foreground(&mut source, &m.seq, &m.scenery)?;
        let hard = match &mut scorer {
            Some((model, p)) => Some(scored_beams(model, &m.seq, &m.scenery, *p)?),
            None => None,
        };
        let scored_hard_beams = hard.as_ref().map(|h| h.values().map(|beams| beams.iter().filter(|&&b| b).count()).sum::<usize>());
        if let (Some(n), Some(p)) = (scored_hard_beams, args.hard_negative_score) {
            eprintln!(
                "drow adapt: {}: {n} scenery beams ({:.2}%) where {} puts a foreground of {p} or more: the hard negatives first",
                m.seq.name,
                100.0 * n as f64 / m.counts.scenery_beams.max(1) as f64,
                mining_path.display()
            );
        }
        let c = &m.counts;
        eprintln!(
            "drow adapt: {}: {:.0} s, {} labelled frames; scenery: {} cells, {:.0}% of the returns, {} beams (source model's foreground on them {:.4}); movers: {} of {} confirmed tracks, {} person labels",
            m.seq.name,
            c.duration_s,
            c.labelled_frames,
            c.scenery_cells,
            100.0 * c.static_share,
            c.scenery_beams,
            before,
            c.movers,
            c.tracks,
            c.person_labels
        );
        reports.push(RecordingReport { recording: m.recording, counts: m.counts, scenery_foreground_before: before, scored_hard_beams });
        sources.push(m.seq);
        masks.push(Some(m.scenery));
        hard_masks.push(hard);
    }
    // 2. Hand labels, where given, and the simulator's data.
    let labelled = if args.labelled.is_empty() { Vec::new() } else { load_sequences(&args.labelled, sensor.as_ref())? };
    let sim_dir = match &args.sim {
        Some(dir) => dir.clone(),
        None => simulate(&args.out.join("sim"), args.sim_frames)?,
    };
    let simulated = load_sequences(std::slice::from_ref(&sim_dir), None)?;
    let labelled_names = labelled.iter().map(|s| s.prefix.display().to_string()).collect();
    masks.extend((0..labelled.len() + simulated.len()).map(|_| None));
    hard_masks.extend((0..labelled.len() + simulated.len()).map(|_| None));
    sources.extend(labelled);
    sources.extend(simulated);

    // 3. Shards, then the trainer.
    let shards = args.out.join("shards");
    let backgrounds: Vec<Background> = masks.iter().zip(&hard_masks).map(|(allowed, hard)| Background { allowed: allowed.as_ref(), hard: hard.as_ref() }).collect();
    let manifest = export_masked(&sources, &backgrounds, &export, &shards)?;
    eprintln!("drow adapt: {}: per class {:?} (bg, wc, wa, wp), {} of the background from {}", shards.display(), manifest.class_counts, manifest.hard_negatives, hard_source(&args));
    let mining_wall_s = started.elapsed().as_secs_f64();
    let record = AdaptationRecord {
        mining_model: match &args.reuse_pseudo_labels {
            Some(dir) => format!("the pseudo-labels in {}", dir.display()),
            None => args.mining_model.clone().unwrap_or_else(|| args.model.clone()),
        },
        recordings: &reports,
        labelled: labelled_names,
        simulated: sim_dir.display().to_string(),
        params: &params,
        negatives_per_frame: args.negatives_per_frame,
        hard_negatives: manifest.hard_negatives,
        hard_negative_score: args.hard_negative_score,
        hard_negative_copies: args.hard_negative_copies,
        class_counts: manifest.class_counts,
        mining_wall_s: (mining_wall_s * 10.0).round() / 10.0,
    };
    let record_path = args.out.join("adaptation.json");
    std::fs::write(&record_path, serde_json::to_string_pretty(&record)? + "\n").with_context(|| format!("writing {}", record_path.display()))?;
    let mut train = Command::new(&python);
    train.arg(&trainer).arg("--shards").arg(&shards).arg("--out").arg(&args.out).arg("--init").arg(&model_path).arg("--adaptation").arg(&record_path);
    train.args(["--name", &name, "--steps", &args.steps.to_string(), "--batch", &args.batch.to_string(), "--lr", &args.lr.to_string(), "--lr-final", &args.lr_final.to_string(), "--device", args.device.name()]);
    if args.threads > 0 {
        train.args(["--threads", &args.threads.to_string()]);
    }
    let status = train.status().with_context(|| format!("running {}", python.display()))?;
    if !status.success() {
        bail!("the trainer failed ({status}); its messages are above");
    }

    // 4. What the adaptation did to this site's scenery, and the card.
    let adapted_path = args.out.join(format!("{name}.onnx"));
    let mut adapted = DrowModel::load(&adapted_path, &opts)?;
    let mut after = Vec::new();
    for (seq, mask) in sources.iter().zip(&masks).take(reports.len()) {
        after.push(scenery_foreground(&mut adapted, seq, mask.as_ref().expect("recordings have masks"))?);
    }
    for (r, a) in reports.iter().zip(&after) {
        eprintln!("drow adapt: {}: foreground on the scenery {:.4} -> {a:.4}", r.recording, r.scenery_foreground_before);
    }
    let card = args.out.join(format!("{name}.card.md"));
    std::fs::write(&card, model_card(&name, &meta.name, &reports, &after, &record, &args, started.elapsed().as_secs_f64())).with_context(|| format!("writing {}", card.display()))?;
    let summary = args.out.join("adaptation-result.json");
    let result = serde_json::json!({ "model": adapted_path, "scenery_foreground": reports.iter().zip(&after).map(|(r, a)| serde_json::json!({"recording": r.recording, "before": r.scenery_foreground_before, "after": a})).collect::<Vec<_>>(), "wall_s": started.elapsed().as_secs_f64() });
    std::fs::write(&summary, serde_json::to_string_pretty(&result)? + "\n")?;
    eprintln!("drow adapt: {} and its int8 model, card {} ({:.0} s in all)", adapted_path.display(), card.display(), started.elapsed().as_secs_f64());
    Ok(())
}

/// The unlabelled recordings as sequences, their labels dropped: adaptation never reads them.
fn unlabelled(args: &Args, sensor: Option<&SensorProfile>) -> anyhow::Result<Vec<Sequence>> {
    let mut sequences = drow_service::ingest::load_inputs("drow adapt", &args.recordings, sensor, args.topic.as_deref(), args.odom_topic.as_deref())?;
    for seq in &mut sequences {
        seq.labels.clear();
    }
    Ok(sequences)
}

/// One recording's pseudo-labels: the sequence with them as its labels, and its scenery beams.
struct Mined {
    seq: Sequence,
    scenery: BackgroundMask,
    recording: String,
    counts: MinedCounts,
}

/// Writes the pseudo-labelled sequence as DROW files under `dir` (`drow render --data` shows its
/// person labels, `drow eval` scores against them), its scenery beams per labelled frame as
/// `NAME.scenery.jsonl` (`{"seq": N, "beams": [i, ...]}`) and what was mined as
/// `NAME.mined.json`: for inspecting, and for `--reuse-pseudo-labels`.
fn write_pseudo_labels(dir: &Path, seq: &Sequence, scenery: &BackgroundMask, recording: &str, counts: &MinedCounts) -> anyhow::Result<()> {
    let prefix = dir.join(&seq.name);
    seq.save(&prefix)?;
    let path = with_ext(&prefix, "scenery.jsonl");
    let mut text = String::new();
    for (&row, mask) in scenery {
        let beams: Vec<usize> = (0..mask.len()).filter(|&i| mask[i]).collect();
        text += &serde_json::json!({ "seq": seq.scans[row].seq, "beams": beams }).to_string();
        text.push('\n');
    }
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    let path = with_ext(&prefix, "mined.json");
    let record = serde_json::json!({ "recording": recording, "counts": counts });
    std::fs::write(&path, serde_json::to_string_pretty(&record)? + "\n").with_context(|| format!("writing {}", path.display()))
}

/// The pseudo-labels [`write_pseudo_labels`] wrote into `dir`.
fn read_pseudo_labels(dir: &Path) -> anyhow::Result<Vec<Mined>> {
    let mut mined = Vec::new();
    for seq in load_sequences(&[dir.to_path_buf()], None)? {
        let path = with_ext(&seq.prefix, "mined.json");
        let text = std::fs::read_to_string(&path).with_context(|| format!("{}: not written by drow adapt (reading {})", dir.display(), path.display()))?;
        let record: serde_json::Value = serde_json::from_str(&text).with_context(|| format!("{}: invalid JSON", path.display()))?;
        let counts: MinedCounts = serde_json::from_value(record["counts"].clone()).with_context(|| format!("{}: field 'counts'", path.display()))?;
        let recording = record["recording"].as_str().with_context(|| format!("{}: field 'recording' is missing", path.display()))?.to_string();
        let path = with_ext(&seq.prefix, "scenery.jsonl");
        let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
        let mut scenery = BackgroundMask::new();
        for (k, line) in text.lines().enumerate() {
            #[derive(serde::Deserialize)]
            struct Line {
                seq: u64,
                beams: Vec<usize>,
            }
            let l: Line = serde_json::from_str(line).with_context(|| format!("{}:{}: invalid line", path.display(), k + 1))?;
            let row = seq.row_of_seq(l.seq).with_context(|| format!("{}:{}: seq {} is no scan of {}", path.display(), k + 1, l.seq, seq.name))?;
            let mut mask = vec![false; seq.sensor.n_beams];
            for b in l.beams {
                *mask.get_mut(b).with_context(|| format!("{}:{}: beam {b} of a {}-beam scan", path.display(), k + 1, seq.sensor.n_beams))? = true;
            }
            scenery.insert(row, mask);
        }
        mined.push(Mined { seq, scenery, recording, counts });
    }
    Ok(mined)
}

/// Simulates `frames` frames of each built-in world (every sensor profile, every 5th frame
/// labelled) into `dir`, unless it already holds them.
fn simulate(dir: &Path, frames: usize) -> anyhow::Result<PathBuf> {
    for (k, world) in ["care-home-aisle", "office", "open-hall"].into_iter().enumerate() {
        let out = dir.join(world);
        if out.exists() {
            continue;
        }
        let spec = DatasetSpec {
            out: out.clone(),
            sequences: 1,
            frames,
            seed: 1000 + k as u64,
            profiles: parse_profiles("mix")?,
            world: WorldConfig::load(world)?,
            split: false,
            only_split: None,
            policy: LabelPolicy::every(5),
        };
        write_dataset(&spec).with_context(|| format!("simulating into {}", out.display()))?;
    }
    Ok(dir.to_path_buf())
}

/// Frames of a recording whose scenery is scored before and after (evenly spaced): enough for a
/// mean, at a fraction of a detection pass.
const SCORED_FRAMES: usize = 100;

/// Mean foreground probability (1 - background) of `model` on the scenery beams of (up to
/// [`SCORED_FRAMES`] of) `seq`'s labelled frames.
fn scenery_foreground(model: &mut DrowModel, seq: &Sequence, scenery: &BackgroundMask) -> anyhow::Result<f64> {
    let every = scenery.len().div_ceil(SCORED_FRAMES).max(1);
    let (mut sum, mut count) = (0.0, 0usize);
    for_scenery_scores(model, seq, scenery, every, |_, scores| {
        sum += scores.iter().map(|&(_, p)| p as f64).sum::<f64>();
        count += scores.len();
    })?;
    Ok(sum / count.max(1) as f64)
}

/// The scenery beams of every labelled frame of `seq` on which `model`'s foreground probability
/// is at least `min_foreground`.
fn scored_beams(model: &mut DrowModel, seq: &Sequence, scenery: &BackgroundMask, min_foreground: f32) -> anyhow::Result<BackgroundMask> {
    let mut hard = BackgroundMask::new();
    for_scenery_scores(model, seq, scenery, 1, |row, scores| {
        let mut beams = vec![false; seq.sensor.n_beams];
        scores.iter().filter(|&&(_, p)| p >= min_foreground).for_each(|&(i, _)| beams[i] = true);
        hard.insert(row, beams);
    })?;
    Ok(hard)
}

/// Runs `model` on the scenery beams of every `every`-th labelled frame of `seq` and hands each
/// frame's row and (beam, foreground probability) pairs to `each`.
fn for_scenery_scores(model: &mut DrowModel, seq: &Sequence, scenery: &BackgroundMask, every: usize, mut each: impl FnMut(usize, &[(usize, f32)])) -> anyhow::Result<()> {
    let mut builder = CutoutBuilder::new(&model.meta().cutout, &seq.sensor)?;
    let per_beam = builder.output_len() / seq.sensor.n_beams;
    let (mut frame, mut picked, mut probs, mut votes, mut scores) = (vec![0.0; builder.output_len()], Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (&row, mask) in scenery.iter().step_by(every) {
        let beams: Vec<usize> = (0..mask.len()).filter(|&i| mask[i]).collect();
        if beams.is_empty() {
            continue;
        }
        builder.sequence_row_into(seq, row, &mut frame)?;
        picked.clear();
        for &i in &beams {
            picked.extend_from_slice(&frame[i * per_beam..(i + 1) * per_beam]);
        }
        probs.resize(4 * beams.len(), 0.0);
        votes.resize(2 * beams.len(), 0.0);
        model.infer(&picked, beams.len(), &mut probs, &mut votes)?;
        scores.clear();
        scores.extend(beams.iter().zip(probs.chunks(4)).map(|(&i, p)| (i, 1.0 - p[0])));
        each(row, &scores);
    }
    Ok(())
}

/// Where the hard negatives came from, in words.
fn hard_source(args: &Args) -> String {
    match args.hard_negative_score {
        Some(p) => {
            let copies = match args.hard_negative_copies {
                1 => String::new(),
                n => format!(" (each written {n} times)"),
            };
            format!("the scenery beams {} scored {p} or more as foreground{copies}, then leg-sized blobs", args.mining_model.as_deref().unwrap_or(&args.model))
        }
        None => "leg-sized blobs".into(),
    }
}

fn model_card(name: &str, source: &str, reports: &[RecordingReport], after: &[f64], record: &AdaptationRecord, args: &Args, wall_s: f64) -> String {
    // A run on hand labels alone mined nothing: no mining time, table or pseudo-labelling parameters.
    let mined = !reports.is_empty();
    let mining = if mined { format!(", of which {:.0} s mining", record.mining_wall_s) } else { String::new() };
    let mut card = format!(
        "# {name}\n\n`{source}` adapted to a site by `drow adapt` ({} steps of {}, learning rate {} -> {}, on {}, {:.0} s in all{mining}).\n\n",
        args.steps,
        args.batch,
        args.lr,
        args.lr_final,
        args.device.name(),
        wall_s,
    );
    if mined {
        card += "| recording | s | odometry | labelled frames | scenery beams | scenery share | movers / tracks | person labels | foreground on scenery before -> after |\n|---|---|---|---|---|---|---|---|---|\n";
    } else {
        card += "No unlabelled recordings, so no pseudo-labels: hand labels and simulated data only.\n";
    }
    for (r, a) in reports.iter().zip(after) {
        let c = &r.counts;
        card += &format!(
            "| {} | {:.0} | {} | {} | {} | {:.0}% | {} / {} | {} | {:.4} -> {a:.4} |\n",
            r.recording,
            c.duration_s,
            if c.odometry { "yes" } else { "no" },
            c.labelled_frames,
            c.scenery_beams,
            100.0 * c.static_share,
            c.movers,
            c.tracks,
            c.person_labels,
            r.scenery_foreground_before
        );
    }
    card += &format!(
        "\nHand-labelled sequences: {}. Simulated data mixed in: `{}`. Exported samples per class (bg, wc, wa, wp): {:?}, {} of the background from {}.\n\
         Voting: the source model's.{}\n",
        if record.labelled.is_empty() { "none".to_string() } else { record.labelled.join(", ") },
        record.simulated,
        record.class_counts,
        record.hard_negatives,
        hard_source(args),
        if mined { " The pseudo-labelling parameters are in the model's metadata (`adaptation`)." } else { "" }
    );
    card
}
