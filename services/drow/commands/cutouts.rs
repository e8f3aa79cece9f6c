//! `drow cutouts`: the network input of one scan of a recording, as a `.npy` file.
//!
//! Writes the `(beams, T, samples)` float32 temporal cutouts of csv row `--frame` of the
//! sequence `--data` (see `drow_core::cutout`), e.g. to inspect them or to compare with another
//! implementation.

use anyhow::{bail, Context};
use drow_core::cutout::{CutoutBuilder, Odometry};
use drow_core::dataset::{read_odom, with_ext, Sequence};
use drow_core::sensor::SensorProfile;
use std::path::PathBuf;
use super::cutout_args::CutoutArgs;

#[derive(clap::Args)]
pub struct Args {
    /// Sequence prefix (`PATH/NAME`, or its `.csv`).
    #[arg(long, value_name = "PREFIX")]
    data: PathBuf,
    /// Csv row (0-based line index) of the scan to cut.
    #[arg(long, value_name = "ROW")]
    frame: usize,
    #[command(flatten)]
    cutout: CutoutArgs,
    /// Odometry file (`seq,time,x,y,phi`) to use instead of PREFIX.odom2.
    #[arg(long, value_name = "FILE")]
    odom: Option<PathBuf>,
    /// Sensor profile (built-in name or TOML) for a sequence without `.sensor.json`.
    #[arg(long, value_name = "PROFILE")]
    sensor: Option<String>,
    /// Output `.npy` file.
    #[arg(long, value_name = "FILE.npy")]
    out: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let params = args.cutout.params()?;
    let sensor = args.sensor.as_deref().map(SensorProfile::load).transpose()?;
    let mut seq = Sequence::load(&args.data, sensor.as_ref())?;
    if let Some(path) = &args.odom {
        seq.odom = Some(read_odom(path)?);
    }
    if params.odometry == Odometry::Rotation && seq.odom.is_none() {
        bail!(
            "--odometry rotation needs odometry: {} does not exist (or give --odom FILE)",
            with_ext(&seq.prefix, "odom2").display()
        );
    }
    let mut builder = CutoutBuilder::new(&params, &seq.sensor)?;
    let mut out = vec![0.0f32; builder.output_len()];
    builder.sequence_row_into(&seq, args.frame, &mut out)?;
    let shape = builder.shape();
    drow_io::npy::write(&args.out, &shape, &out).with_context(|| "writing the cutouts")?;
    println!(
        "{}: {} row {} (seq {}) -> {:?} float32, {}",
        args.out.display(),
        seq.name,
        args.frame,
        seq.scans[args.frame].seq,
        shape,
        params.to_json()
    );
    Ok(())
}
