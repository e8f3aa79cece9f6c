//! Where a command that tunes a model (`tune-voting`, `tune-gate`) writes it: `--out`, or
//! `--in-place`, and `--also` for siblings (the int8 model) that receive the same change.

use anyhow::bail;
use drow_io::onnx_props::read_drow_metadata;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("dest").args(["out", "in_place"])))]
pub struct ModelOut {
    /// Write the tuned model here.
    #[arg(long, value_name = "OUT.onnx")]
    pub out: Option<PathBuf>,
    /// Rewrite the model file itself.
    #[arg(long)]
    pub in_place: bool,
    /// Other models (e.g. the int8 sibling) to receive the same change, in place.
    #[arg(long, value_name = "OTHER.onnx", num_args = 1..)]
    pub also: Vec<PathBuf>,
}

impl ModelOut {
    /// Fails early (before minutes of search) on an `--also` model that cannot be read, or
    /// `--also` without a destination for the model itself.
    pub fn check(&self) -> anyhow::Result<()> {
        for p in &self.also {
            read_drow_metadata(p)?;
        }
        if !self.also.is_empty() && self.out.is_none() && !self.in_place {
            bail!("--also needs --out or --in-place (the tuned model itself must be written too)");
        }
        Ok(())
    }

    /// `(source, destination)` of every model to write, the tuned one first; empty when
    /// nothing is to be written.
    pub fn targets(&self, model: &Path) -> Vec<(PathBuf, PathBuf)> {
        let dest = match (&self.out, self.in_place) {
            (Some(out), _) => out.clone(),
            (None, true) => model.to_path_buf(),
            (None, false) => return Vec::new(),
        };
        std::iter::once((model.to_path_buf(), dest)).chain(self.also.iter().map(|p| (p.clone(), p.clone()))).collect()
    }
}
