//! `drow track`: the tracker offline, over `drow detect --all-frames` detections of recordings,
//! writing one JSON line per track and frame, and optionally the confirmed tracks as detections
//! that `drow eval` scores like any detector's.

use anyhow::Context;
use drow_core::dataset::load_sequences;
use drow_core::detections::{read_jsonl, write_json_lines, write_jsonl, Detection};
use drow_core::sensor::SensorProfile;
use drow_core::track::{track_sequence, TrackState, TrackerParams};
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// Detections of every frame (`drow detect --all-frames`), JSON lines.
    #[arg(long, value_name = "DETS.jsonl")]
    detections: PathBuf,
    /// The recordings they were detected on (their times and odometry): prefixes or directories.
    #[arg(long, value_name = "PREFIX_OR_DIR", num_args = 1.., required = true)]
    data: Vec<PathBuf>,
    /// Output: one JSON line per track and frame.
    #[arg(long, value_name = "TRACKS.jsonl")]
    out: PathBuf,
    /// Also write the confirmed tracks as detections (`drow eval`'s format).
    #[arg(long, value_name = "DETS.jsonl")]
    as_detections: Option<PathBuf>,
    /// Tracker parameters (TOML) [default: config/tracker.toml, embedded].
    #[arg(long, value_name = "FILE")]
    tracker: Option<PathBuf>,
    /// Sensor profile for sequences without `.sensor.json` [default: sick-s300].
    #[arg(long, value_name = "PROFILE")]
    sensor: Option<String>,
}

fn create(path: &Path) -> anyhow::Result<std::io::BufWriter<std::fs::File>> {
    Ok(std::io::BufWriter::new(std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let params = match &args.tracker {
        Some(file) => TrackerParams::load(file)?,
        None => TrackerParams::default(),
    };
    let sensor = args.sensor.as_deref().map(SensorProfile::load).transpose()?;
    let sequences = load_sequences(&args.data, sensor.as_ref())?;
    let detections = read_jsonl(&args.detections)?;
    if let Some(d) = detections.iter().find(|d| !sequences.iter().any(|s| s.name == d.sequence)) {
        anyhow::bail!("{}: detections of sequence '{}', which --data does not hold", args.detections.display(), d.sequence);
    }
    let mut out = create(&args.out)?;
    let mut as_detections = args.as_detections.as_deref().map(create).transpose()?;
    for seq in &sequences {
        let mine: Vec<&Detection> = detections.iter().filter(|d| d.sequence == seq.name).collect();
        let (records, report) = track_sequence(seq, &mine, &params)?;
        if report.frames_with_detections * 2 < report.frames && !mine.is_empty() {
            eprintln!(
                "drow track: warning: {}: detections on {} of {} frames; the tracker needs every frame (drow detect --all-frames)",
                seq.name, report.frames_with_detections, report.frames
            );
        }
        write_json_lines(&mut out, &records)?;
        if let Some(w) = &mut as_detections {
            let dets: Vec<Detection> = records.iter().filter(|r| r.state == TrackState::Confirmed).map(|r| r.as_detection()).collect();
            write_jsonl(w, &dets)?;
        }
        let confirmed = records.iter().filter(|r| r.state == TrackState::Confirmed).count();
        eprintln!(
            "drow track: {}: {} frames, {} tracks, {} confirmed track-frames, {} resets, {} detections skipped",
            seq.name, report.frames, report.tracks, confirmed, report.resets, report.skipped
        );
    }
    out.flush().with_context(|| format!("writing {}", args.out.display()))?;
    if let Some(w) = &mut as_detections {
        w.flush()?;
    }
    Ok(())
}
