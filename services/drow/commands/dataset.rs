//! `drow dataset export`: training shards from DROW-format data (see `drow_io::shards`).

use anyhow::bail;
use drow_core::cutout::Odometry;
use drow_core::dataset::{load_sequences, with_ext};
use drow_core::sensor::SensorProfile;
use drow_io::shards::{export, export_scans, ExportOptions, ShardEntry, SourceEntry};
use std::path::PathBuf;
use super::cutout_args::CutoutArgs;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Sub,
}

#[derive(clap::Subcommand)]
enum Sub {
    /// Write the labelled frames' cutouts, classes and vote offsets as .npy shards + manifest.
    Export(ExportArgs),
}

#[derive(clap::Args)]
struct ExportArgs {
    /// Sequence prefixes or dataset directories (flat or train/ val/ test/).
    #[arg(long, value_name = "PREFIX_OR_DIR", num_args = 1.., required = true)]
    data: Vec<PathBuf>,
    #[command(flatten)]
    cutout: CutoutArgs,
    /// Output directory.
    #[arg(long, value_name = "SHARDS")]
    out: PathBuf,
    /// Write whole scans for DR-SPAAM training instead of single beams: per labelled frame the
    /// T=1 cutouts of every beam of it and its T-1 predecessors (format drow-scan-shards/1);
    /// needs --time-steps 1 and no odometry.
    #[arg(long, value_name = "T", conflicts_with_all = ["negatives_per_frame", "hard_negatives"])]
    scan_history: Option<usize>,
    /// Background beams per labelled frame, drawn at random [default: all].
    #[arg(long, value_name = "K")]
    negatives_per_frame: Option<usize>,
    /// Share of those background beams drawn from leg-sized blobs (posts, chair legs), which
    /// uniform draws pick only in proportion to the beams they cover.
    #[arg(long, value_name = "FRACTION", default_value_t = 0.0, requires = "negatives_per_frame")]
    hard_negatives: f64,
    /// Seed of the background sampling.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Samples per shard file [default: 100000 beams, or 256 frames with --scan-history].
    #[arg(long, value_name = "N")]
    shard_size: Option<usize>,
    /// Sensor profile for sequences without `.sensor.json` [default: sick-s300].
    #[arg(long, value_name = "PROFILE")]
    sensor: Option<String>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let Sub::Export(args) = args.command;
    let cutout = args.cutout.params()?;
    let sensor = args.sensor.as_deref().map(SensorProfile::load).transpose()?;
    let sequences = load_sequences(&args.data, sensor.as_ref())?;
    if let Some(history) = args.scan_history {
        let m = export_scans(&sequences, &cutout, history, args.shard_size.unwrap_or(256), &args.out)?;
        let (total, frames) = totals(&m.shards, &m.sources);
        println!(
            "{}: {} samples (whole scans, history {}) from {} labelled frames of {} sequences in {} shards; per class over all beams {:?} (bg, wc, wa, wp)",
            args.out.display(),
            total,
            history,
            frames,
            m.sources.len(),
            m.shards.len(),
            m.class_counts
        );
        return Ok(());
    }
    if cutout.odometry == Odometry::Rotation {
        if let Some(s) = sequences.iter().find(|s| s.odom.is_none()) {
            bail!("--odometry rotation needs odometry, but {} does not exist", with_ext(&s.prefix, "odom2").display());
        }
    }
    let opts = ExportOptions { cutout, negatives_per_frame: args.negatives_per_frame, hard_negative_fraction: args.hard_negatives, given_hard_copies: 1, seed: args.seed, shard_size: args.shard_size.unwrap_or(100_000) };
    let m = export(&sequences, &opts, &args.out)?;
    let (total, frames) = totals(&m.shards, &m.sources);
    println!(
        "{}: {} samples from {} labelled frames of {} sequences in {} shards; per class {:?} (bg, wc, wa, wp); {} of the background drawn as hard negatives",
        args.out.display(),
        total,
        frames,
        m.sources.len(),
        m.shards.len(),
        m.class_counts,
        m.hard_negatives
    );
    Ok(())
}

/// Samples and labelled frames of an export, for its summary line.
fn totals(shards: &[ShardEntry], sources: &[SourceEntry]) -> (usize, usize) {
    (shards.iter().map(|s| s.count).sum(), sources.iter().map(|s| s.frames).sum())
}
