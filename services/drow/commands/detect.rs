//! `drow detect`: the offline detector over recordings, writing `drow eval`'s JSON lines.

use anyhow::Context;
use drow_core::model::resolve_model_path;
use drow_core::sensor::SensorProfile;
use drow_core::voting::VotingParams;
use drow_runtime::detector::Detector;
use drow_runtime::model::{DrowModel, GateArgs};
use drow_runtime::runtime::{Device, RuntimeOptions};
use drow_service::stages::voting::StaticSceneArgs;
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    /// Model file (.onnx) or the name of a shipped model (e.g. drow3-t1).
    #[arg(long, value_name = "M.onnx")]
    model: String,
    /// Sequence prefixes or dataset directories; or recordings: ROS1 bags, rosbag2 (directory,
    /// `.mcap`, `.db3`) with --topic, `drow record` MCAP files (every frame of a recording is
    /// detected: it has no labels).
    #[arg(long, value_name = "PREFIX_OR_DIR", num_args = 1.., required = true)]
    data: Vec<PathBuf>,
    /// A bag's `sensor_msgs/LaserScan` topic.
    #[arg(long)]
    topic: Option<String>,
    /// A bag's `nav_msgs/Odometry` topic [default: its first].
    #[arg(long)]
    odom_topic: Option<String>,
    /// Output JSON-lines file (`-` for stdout).
    #[arg(long, value_name = "DETS.jsonl")]
    out: PathBuf,
    /// Detect on every frame, not only the labelled ones.
    #[arg(long)]
    all_frames: bool,
    /// Only csv rows in this half-open range, e.g. `400..440` (with --all-frames: every row in it).
    #[arg(long, value_name = "START..END", value_parser = parse_rows)]
    rows: Option<std::ops::Range<usize>>,
    /// ONNX Runtime intra-op threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    #[arg(long, value_enum, default_value_t = Device::Cpu)]
    device: Device,
    /// Voting parameters (TOML) instead of the model's own.
    #[arg(long, value_name = "FILE")]
    voting: Option<PathBuf>,
    #[command(flatten)]
    static_scene: StaticSceneArgs,
    #[command(flatten)]
    gate: GateArgs,
    /// Sensor profile for sequences without `.sensor.json` [default: sick-s300].
    #[arg(long, value_name = "PROFILE")]
    sensor: Option<String>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let sensor = args.sensor.as_deref().map(SensorProfile::load).transpose()?;
    let sequences = drow_service::ingest::load_inputs("drow detect", &args.data, sensor.as_ref(), args.topic.as_deref(), args.odom_topic.as_deref())?;
    let opts = RuntimeOptions { threads: args.threads, device: args.device, ..Default::default() };
    let mut model = DrowModel::load(&resolve_model_path(&args.model), &opts)?;
    args.gate.apply(&mut model)?;
    let voting = args.voting.as_deref().map(VotingParams::load).transpose()?;
    let mut detector = Detector::new(model, voting)?;
    if let Some(params) = args.static_scene.params()? {
        detector = detector.with_static_scene(params)?;
    }
    let mut sink: Box<dyn Write> = if args.out.as_os_str() == "-" {
        Box::new(std::io::stdout().lock())
    } else {
        Box::new(std::io::BufWriter::new(
            std::fs::File::create(&args.out).with_context(|| format!("creating {}", args.out.display()))?,
        ))
    };
    let (mut frames, mut total) = (0usize, 0usize);
    let start = Instant::now();
    for seq in &sequences {
        let every = args.all_frames || seq.labels.is_empty() && drow_service::ingest::is_recording(&seq.prefix);
        let mut rows: Vec<usize> = if every { (0..seq.scans.len()).collect() } else { seq.labelled_rows() };
        if let Some(range) = &args.rows {
            rows.retain(|r| range.contains(r));
        }
        let dets = detector.detect_rows(seq, &rows)?;
        drow_core::detections::write_jsonl(&mut sink, &dets).with_context(|| format!("writing {}", args.out.display()))?;
        frames += rows.len();
        total += dets.len();
    }
    sink.flush()?;
    let secs = start.elapsed().as_secs_f64();
    let count = detector.model().gate_count();
    let screen = if detector.model().screen().is_some() {
        format!(" (the screen ran on {:.1}%)", 100.0 * count.screened_share())
    } else {
        String::new()
    };
    eprintln!(
        "drow detect: {} detections on {frames} frames of {} sequences in {secs:.1} s ({:.1} ms/frame), the network evaluated {:.1}% of the beams{screen} -> {}",
        total,
        sequences.len(),
        1e3 * secs / frames.max(1) as f64,
        100.0 * count.share(),
        args.out.display()
    );
    Ok(())
}

pub fn parse_rows(text: &str) -> Result<std::ops::Range<usize>, String> {
    let (a, b) = text.split_once("..").ok_or_else(|| format!("'{text}': expected START..END (END excluded)"))?;
    let start = a.trim().parse::<usize>().map_err(|e| format!("'{a}': {e}"))?;
    let end = b.trim().parse::<usize>().map_err(|e| format!("'{b}': {e}"))?;
    if start >= end {
        return Err(format!("'{text}': empty range"));
    }
    Ok(start..end)
}
