//! `drow render`: draws one frame of a sequence (scan, labels, optionally detections) as PNG.

use anyhow::Context;
use drow_core::dataset::Sequence;
use drow_plot::render::{render_frame, RenderOptions};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Sequence prefix (or its .csv).
    #[arg(long)]
    data: PathBuf,
    /// Row (0-based line of the .csv) of the frame to draw.
    #[arg(long)]
    frame: usize,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
    /// Detections (JSON lines) to draw as crosses.
    #[arg(long)]
    detections: Option<PathBuf>,
    /// Half-width of the view in metres (default: fit the returns).
    #[arg(long)]
    extent: Option<f64>,
    /// Image width and height in pixels.
    #[arg(long, num_args = 2, value_names = ["W", "H"], default_values_t = [1000, 800])]
    size: Vec<u32>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let seq = Sequence::load(&a.data, None)?;
    let dets = match &a.detections {
        Some(p) => drow_core::detections::read_jsonl(p)?,
        None => Vec::new(),
    };
    if let Some(e) = a.extent {
        anyhow::ensure!(e.is_finite() && e > 0.0, "--extent {e}: need a positive number of metres");
    }
    anyhow::ensure!(a.size.iter().all(|&s| (100..=8000).contains(&s)), "--size {:?}: need 100..8000 pixels", a.size);
    let opts = RenderOptions { size: (a.size[0], a.size[1]), extent_m: a.extent };
    render_frame(&seq, a.frame, &dets, &a.out, &opts).with_context(|| format!("rendering {}", a.out.display()))?;
    println!("wrote {}", a.out.display());
    Ok(())
}
