//! The cutout flags shared by every command that makes network input.

use drow_core::cutout::{CutoutParams, Odometry, Variant};
use std::path::PathBuf;

#[derive(clap::Args, Clone, Debug)]
pub struct CutoutArgs {
    /// Scans per cutout, oldest first [default: 1, or the --cutout-config value].
    #[arg(long, value_name = "T")]
    pub time_steps: Option<usize>,
    /// Motion compensation of the past scans; `rotation` reads PREFIX.odom2
    /// [default: none, or the --cutout-config value].
    #[arg(long, value_enum)]
    pub odometry: Option<OdometryArg>,
    /// Cut each past scan around its own range instead of the current beam's window.
    #[arg(long)]
    pub naive: bool,
    /// Cutout parameters (TOML, see config/cutouts.toml); the flags above override it.
    #[arg(long = "cutout-config", alias = "config", value_name = "FILE")]
    pub config: Option<PathBuf>,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum OdometryArg {
    None,
    Rotation,
}

impl CutoutArgs {
    /// The parameters these flags describe, validated.
    pub fn params(&self) -> drow_core::Result<CutoutParams> {
        let mut params = match &self.config {
            Some(path) => CutoutParams::load(path)?,
            None => CutoutParams::default(),
        };
        if let Some(t) = self.time_steps {
            params.time_steps = t;
        }
        if let Some(o) = self.odometry {
            params.odometry = match o {
                OdometryArg::None => Odometry::None,
                OdometryArg::Rotation => Odometry::Rotation,
            };
        }
        if self.naive {
            params.variant = Variant::Naive;
        }
        params.validate()?;
        Ok(params)
    }
}
