//! What a command that tunes a model on labelled validation data reads (`tune-voting`,
//! `tune-gate`): the model, the sequences, threads, device and sensor, and the network run
//! once over them.

use drow_core::dataset::{load_sequences, Sequence};
use drow_core::model::resolve_model_path;
use drow_core::sensor::SensorProfile;
use drow_runtime::detector::Detector;
use drow_runtime::model::DrowModel;
use drow_runtime::runtime::{Device, RuntimeOptions};
use drow_runtime::tune::{disambiguate_names, FrameCache};
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct TuneInputs {
    /// Model file (.onnx) or the name of a shipped model.
    #[arg(long, value_name = "M.onnx")]
    pub model: String,
    /// Validation sequences: prefixes or dataset directories.
    #[arg(long, value_name = "PREFIX_OR_DIR", num_args = 1.., required = true)]
    pub data: Vec<PathBuf>,
    /// Threads: ONNX Runtime intra-op while predicting, and voting (0: all cores).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    #[arg(long, value_enum, default_value_t = Device::Cpu)]
    pub device: Device,
    /// Sensor profile for sequences without `.sensor.json` [default: sick-s300].
    #[arg(long, value_name = "PROFILE")]
    pub sensor: Option<String>,
}

/// The inputs, read.
pub struct Loaded {
    pub sequences: Vec<Sequence>,
    pub model: DrowModel,
    /// The thread count resolved (0 asked: every core).
    pub threads: usize,
    /// What the model was loaded with (a written model is loaded back with the same).
    pub opts: RuntimeOptions,
}

impl TuneInputs {
    /// The model file `--model` names.
    pub fn model_path(&self) -> PathBuf {
        resolve_model_path(&self.model)
    }

    /// The sequences (names made unique) and the model.
    pub fn load(&self) -> anyhow::Result<Loaded> {
        let sensor = self.sensor.as_deref().map(SensorProfile::load).transpose()?;
        let mut sequences = load_sequences(&self.data, sensor.as_ref())?;
        disambiguate_names(&mut sequences);
        let threads = if self.threads == 0 { std::thread::available_parallelism().map_or(1, |n| n.get()) } else { self.threads };
        let opts = RuntimeOptions { threads, device: self.device, ..Default::default() };
        let model = DrowModel::load(&self.model_path(), &opts)?;
        Ok(Loaded { sequences, model, threads, opts })
    }

    /// `--data` as given, for the tuning record in the metadata.
    pub fn data_names(&self) -> Vec<String> {
        self.data.iter().map(|p| p.display().to_string()).collect()
    }
}

/// The network over every labelled frame of `sequences`, once (what every trial then re-votes);
/// says how long it took.
pub fn predict<'a>(command: &str, detector: &mut Detector, sequences: &'a [Sequence]) -> anyhow::Result<FrameCache<'a>> {
    let clock = Instant::now();
    let cache = FrameCache::predict(detector, sequences)?;
    eprintln!(
        "drow {command}: network on {} labelled frames of {} sequences in {:.1} s",
        cache.len(),
        sequences.len(),
        clock.elapsed().as_secs_f64()
    );
    Ok(cache)
}
