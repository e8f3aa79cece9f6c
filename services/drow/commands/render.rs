//! `drow render`: draws one frame of a sequence (scan, labels, optionally detections and
//! `drow track`'s tracks) as PNG, or a run of frames as an animated GIF at the recording's pace.

use anyhow::Context;
use drow_core::dataset::Sequence;
use drow_core::track::TrackRecord;
use drow_plot::render::{render_frame, render_gif, RenderOptions, Scene};
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// Sequence prefix (or its .csv).
    #[arg(long)]
    data: PathBuf,
    /// Row (0-based line of the .csv) of the frame to draw as PNG (with --out).
    #[arg(long, value_name = "ROW", required_unless_present = "frames", conflicts_with = "frames", requires = "out")]
    frame: Option<usize>,
    /// Output PNG of --frame.
    #[arg(long, value_name = "F.png", conflicts_with = "gif")]
    out: Option<PathBuf>,
    /// Rows in this half-open range, e.g. `100..175`, as an animated GIF (with --gif).
    #[arg(long, value_name = "START..END", value_parser = super::detect::parse_rows, requires = "gif")]
    frames: Option<std::ops::Range<usize>>,
    /// Output GIF of --frames: each frame lasts until the next scan's time stamp.
    #[arg(long, value_name = "F.gif", requires = "frames")]
    gif: Option<PathBuf>,
    /// Detections (JSON lines) to draw as crosses.
    #[arg(long, value_name = "DETS.jsonl")]
    detections: Option<PathBuf>,
    /// Only detections whose foreground probability (1 - background) is at least this.
    #[arg(long, value_name = "P", default_value_t = 0.0)]
    min_confidence: f64,
    /// Tracks (`drow track`'s JSON lines) to draw: a ring, id and score per identity, a velocity arrow.
    #[arg(long, value_name = "TRACKS.jsonl")]
    tracks: Option<PathBuf>,
    /// Also draw tentative tracks (dashed); by default only confirmed ones.
    #[arg(long, requires = "tracks")]
    tentative: bool,
    /// Only tracks of at least this score (support times motion: furniture scores low).
    #[arg(long, value_name = "S", default_value_t = 0.0, requires = "tracks")]
    min_score: f64,
    /// Seconds of each track's past positions drawn behind it (0: none).
    #[arg(long, value_name = "S", default_value_t = 2.0)]
    trail: f64,
    /// The velocity arrow points where the track will be after this many seconds.
    #[arg(long, value_name = "S", default_value_t = 1.0)]
    arrow: f64,
    /// Half-width of the view in metres (default: fit the returns).
    #[arg(long)]
    extent: Option<f64>,
    /// Image width and height in pixels.
    #[arg(long, num_args = 2, value_names = ["W", "H"], default_values_t = [1000, 800])]
    size: Vec<u32>,
}

/// `drow track`'s records; an error names the file and line.
fn read_tracks(path: &Path) -> anyhow::Result<Vec<TrackRecord>> {
    Ok(drow_core::detections::read_json_lines(path, "track", |t: &TrackRecord| {
        let values = [t.x, t.y, t.x_odom, t.y_odom, t.vx, t.vy];
        if values.iter().chain(&t.probs).all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err("non-finite value".into())
        }
    })?)
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if let Some(e) = a.extent {
        anyhow::ensure!(e.is_finite() && e > 0.0, "--extent {e}: need a positive number of metres");
    }
    anyhow::ensure!(a.size.iter().all(|&s| (100..=8000).contains(&s)), "--size {:?}: need 100..8000 pixels", a.size);
    anyhow::ensure!(a.trail.is_finite() && a.trail >= 0.0, "--trail {}: need seconds >= 0", a.trail);
    anyhow::ensure!(a.min_confidence.is_finite(), "--min-confidence {}: need a number", a.min_confidence);
    anyhow::ensure!(a.min_score.is_finite(), "--min-score {}: need a number", a.min_score);
    anyhow::ensure!(a.arrow.is_finite() && a.arrow >= 0.0, "--arrow {}: need seconds >= 0", a.arrow);
    let seq = Sequence::load(&a.data, None)?;
    let dets = match &a.detections {
        Some(p) => drow_core::detections::read_jsonl(p)?,
        None => Vec::new(),
    };
    let tracks = match &a.tracks {
        Some(p) => {
            let tracks = read_tracks(p)?;
            if !tracks.is_empty() && !tracks.iter().any(|t| t.sequence == seq.name) {
                let names: std::collections::BTreeSet<&str> = tracks.iter().map(|t| t.sequence.as_str()).collect();
                let names: Vec<String> = names.into_iter().map(|n| format!("'{n}'")).collect();
                anyhow::bail!("{}: no tracks of sequence '{}' (it holds: {})", p.display(), seq.name, names.join(", "));
            }
            tracks
        }
        None => Vec::new(),
    };
    let opts = RenderOptions {
        size: (a.size[0], a.size[1]),
        extent_m: a.extent,
        tentative: a.tentative,
        trail_s: a.trail,
        arrow_s: a.arrow,
        min_confidence: a.min_confidence,
        min_score: a.min_score,
    };
    let scene = Scene::new(&seq, &dets, &tracks);
    match (a.frame, a.out, a.frames, a.gif) {
        (Some(row), Some(out), None, None) => {
            render_frame(&scene, row, &out, &opts).with_context(|| format!("rendering {}", out.display()))?;
            println!("wrote {}", out.display());
        }
        (None, None, Some(rows), Some(gif)) => {
            let report = render_gif(&scene, rows, &gif, &opts).with_context(|| format!("rendering {}", gif.display()))?;
            println!("wrote {} ({} frames, {:.2} s, {} bytes)", gif.display(), report.frames, report.duration_s, report.bytes);
        }
        _ => anyhow::bail!("give --frame ROW --out F.png, or --frames START..END --gif F.gif"),
    }
    Ok(())
}
