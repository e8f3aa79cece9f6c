//! `drow sim`: writes simulated DROW v2 datasets, or prints a dataset's statistics
//! (`--stats DIR`, like the paper's Table I).

use anyhow::Context;
use drow_core::dataset::load_sequences;
use drow_sim::dataset::{parse_profiles, write_dataset, DatasetSpec};
use drow_sim::stats::{dataset_stats, format_table, format_texture, scan_texture};
use drow_sim::{LabelPolicy, WorldConfig};
use std::path::PathBuf;

#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("mode").required(true).args(["out", "stats"])))]
pub struct Args {
    /// Directory to write the dataset into.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the statistics of this dataset directory (or sequence) instead of simulating.
    #[arg(long, conflicts_with = "out")]
    stats: Option<PathBuf>,
    /// Number of sequences.
    #[arg(long, default_value_t = 4)]
    sequences: usize,
    /// Scans per sequence.
    #[arg(long, default_value_t = 1000)]
    frames: usize,
    /// Master seed: the same arguments give byte-identical files.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Sensor profile: a built-in name or TOML file, a comma list, or `mix` (all built-ins).
    #[arg(long, default_value = "sick-s300")]
    profile: String,
    /// World preset (care-home-aisle, office, open-hall) or a world TOML file.
    #[arg(long, default_value = "care-home-aisle")]
    world: String,
    /// Write train/ val/ test/ with disjoint worlds.
    #[arg(long)]
    split: bool,
    /// With --split, write only this split (train, val or test): the same worlds and sequence
    /// indices, e.g. to re-scan the test split with another --profile.
    #[arg(long, requires = "split")]
    only_split: Option<String>,
    /// Label every Nth frame of every batch (1: every frame) instead of the DROW protocol
    /// (every 5th frame of every 4th batch of 100, i.e. 5%).
    #[arg(long)]
    label_every: Option<u64>,
    /// Returns an object needs within its class radius to be labelled.
    #[arg(long, default_value_t = 2)]
    min_returns: usize,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if let Some(dir) = &a.stats {
        let seqs = load_sequences(std::slice::from_ref(dir), None)?;
        print!("{}", format_table(&dataset_stats(&seqs)));
        print!("\n{}", format_texture(&scan_texture(&seqs)));
        return Ok(());
    }
    let out = a.out.expect("clap requires --out or --stats");
    anyhow::ensure!(a.label_every != Some(0), "--label-every 0: need N >= 1");
    anyhow::ensure!(a.min_returns >= 1, "--min-returns 0: need at least one return");
    let mut policy = a.label_every.map_or_else(LabelPolicy::default, LabelPolicy::every);
    policy.min_returns = a.min_returns;
    let spec = DatasetSpec {
        out: out.clone(),
        sequences: a.sequences,
        frames: a.frames,
        seed: a.seed,
        profiles: parse_profiles(&a.profile)?,
        world: WorldConfig::load(&a.world)?,
        split: a.split,
        only_split: a.only_split,
        policy,
    };
    let prefixes = write_dataset(&spec).with_context(|| format!("simulating into {}", out.display()))?;
    println!("wrote {} sequences of {} scans to {}", prefixes.len(), a.frames, out.display());
    Ok(())
}
