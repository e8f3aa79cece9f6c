//! ONNX Runtime, loaded dynamically (`ort` with `load-dynamic`): finding the shared library,
//! the process-wide environment, and a session that runs the DROW network on a cutout tensor.
//!
//! The library is searched, in order: the path given by the caller (config), `ORT_DYLIB_PATH`,
//! then `.venv/libonnxruntime.so` of the project checkout containing the executable or the
//! current directory (where `scripts/setup.sh` links it).

use drow_core::error::{Error, Result};
use ort::session::Session;
use ort::value::TensorRef;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Execution provider choice for a session.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Device {
    /// CPU kernels (default).
    #[default]
    Cpu,
    /// The CUDA execution provider (needs `onnxruntime-gpu`'s library); an error if unavailable.
    Cuda,
}

/// How to open a session.
#[derive(Clone, Debug, Default)]
pub struct RuntimeOptions {
    /// Explicit path of `libonnxruntime.so`.
    pub dylib: Option<PathBuf>,
    /// Intra-op threads (0 = ONNX Runtime's default, all cores).
    pub threads: usize,
    pub device: Device,
}

static ENV: OnceLock<std::result::Result<ort::environment::Environment, String>> = OnceLock::new();

/// Finds ONNX Runtime's shared library (see the module doc for the order).
pub fn find_dylib(explicit: Option<&Path>) -> Result<PathBuf> {
    if let Some(p) = explicit {
        return if p.exists() {
            Ok(p.to_path_buf())
        } else {
            Err(Error::Invalid(format!("ONNX Runtime library {} does not exist", p.display())))
        };
    }
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        let p = PathBuf::from(p);
        return if p.exists() {
            Ok(p)
        } else {
            Err(Error::Invalid(format!("ORT_DYLIB_PATH={} does not exist", p.display())))
        };
    }
    let starts = [std::env::current_exe().ok(), std::env::current_dir().ok()];
    for start in starts.into_iter().flatten() {
        for dir in start.ancestors() {
            let candidate = dir.join(".venv/libonnxruntime.so");
            if candidate.exists() {
                return Ok(candidate);
            }
        }
    }
    Err(Error::Invalid(
        "ONNX Runtime library not found: run scripts/setup.sh (it installs it into .venv), \
         or set ORT_DYLIB_PATH to a libonnxruntime.so"
            .into(),
    ))
}

/// The process-wide ONNX Runtime environment (ONNX Runtime allows only one per process).
/// Honours `DROW_CPU_LEVEL` first ([`crate::cpu_level`]) in the calling thread, which then
/// loads the library or opens sessions and starts their threads.
pub fn environment(dylib: Option<&Path>) -> Result<&'static ort::environment::Environment> {
    crate::cpu_level::apply_from_env()?;
    let env = ENV.get_or_init(|| {
        let path = find_dylib(dylib).map_err(|e| e.to_string())?;
        let builder = ort::init_from(&path).map_err(|e| format!("loading ONNX Runtime from {}: {e}", path.display()))?;
        builder.with_name("drow").build().map_err(|e| format!("ONNX Runtime environment: {e}"))
    });
    env.as_ref().map_err(|e| Error::Invalid(e.clone()))
}

/// An ONNX model loaded into an ONNX Runtime session, with its input/output names checked.
pub struct OnnxSession {
    session: Session,
    path: PathBuf,
    /// Every input's name and declared shape (-1 for dynamic dimensions), in the graph's order.
    inputs: Vec<(String, Vec<i64>)>,
    outputs: Vec<String>,
    /// ONNX Runtime's own per-operator profile is being recorded (`DROW_ORT_PROFILE`).
    profiling: bool,
}

/// `DROW_ORT_PROFILE=PREFIX`: every session records ONNX Runtime's per-operator profile
/// (Chrome trace JSON: chrome://tracing, Perfetto) into `PREFIX<model>_<time>.json`, written when
/// the session closes; a `PREFIX` ending in `/` names a directory, which must exist.
pub const PROFILE_ENV_VAR: &str = "DROW_ORT_PROFILE";

impl Drop for OnnxSession {
    fn drop(&mut self) {
        if self.profiling {
            match self.session.end_profiling() {
                Ok(file) if Path::new(&file).is_file() => tracing::info!("ONNX Runtime profile of {} written to {file}", self.path.display()),
                Ok(file) => tracing::warn!("{PROFILE_ENV_VAR}: the profile of {} was not written to {file}", self.path.display()),
                Err(e) => tracing::warn!("{PROFILE_ENV_VAR}: the profile of {} was not written: {e}", self.path.display()),
            }
        }
    }
}

/// One input of [`OnnxSession::run_inputs`]: name, values, shape.
pub type Input<'a> = (&'a str, &'a [f32], &'a [usize]);

fn model_err(path: &Path, msg: impl std::fmt::Display) -> Error {
    Error::Format { path: path.to_path_buf(), msg: msg.to_string() }
}

impl OnnxSession {
    /// Opens `path`. The model's inputs must be float tensors, and it must have the named outputs.
    pub fn open(path: &Path, opts: &RuntimeOptions, required_outputs: &[&str]) -> Result<Self> {
        if !path.exists() {
            return Err(model_err(path, "model file does not exist"));
        }
        let env = environment(opts.dylib.as_deref())?;
        let mut builder = Session::builder(env).map_err(|e| model_err(path, e))?;
        if opts.threads > 0 {
            builder = builder.with_intra_threads(opts.threads).map_err(|e| model_err(path, e))?;
        }
        // The intra-op threads spin between the operators of a run (that pays) but also after it,
        // by default, waiting for the next: with a screen, the screen's two threads spun while
        // the temporal network's two ran, on 2 cores, and in a service set they spin through the
        // time the voting publisher needs its core. Stopped after each run: the screened
        // drow3-lf-t5-int8 33.5 -> 16.2 ms per scan on 2 threads, a single network unchanged
        // (`drow bench`, session 43).
        builder = builder.with_config_entry("session.force_spinning_stop", "1").map_err(|e| model_err(path, e))?;
        let profile = std::env::var_os(PROFILE_ENV_VAR).filter(|p| !p.is_empty());
        if let Some(prefix) = &profile {
            let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            let mut file = prefix.clone();
            file.push(&stem);
            let file = PathBuf::from(file);
            // ONNX Runtime would say it wrote a profile into a directory that is not there.
            if let Some(dir) = file.parent().filter(|d| !d.as_os_str().is_empty() && !d.is_dir()) {
                return Err(Error::Invalid(format!("{PROFILE_ENV_VAR}={}: directory {} does not exist", prefix.to_string_lossy(), dir.display())));
            }
            builder = builder.with_profiling(&file).map_err(|e| model_err(path, format!("{PROFILE_ENV_VAR}: {e}")))?;
        }
        if opts.device == Device::Cuda {
            use ort::ep::ExecutionProvider;
            let cuda = ort::ep::CUDA::default();
            if !ort::ep::CUDA::is_available().unwrap_or(false) {
                return Err(Error::Invalid(
                    "CUDA execution provider requested but this ONNX Runtime has none \
                     (install onnxruntime-gpu and point ORT_DYLIB_PATH at its library)"
                        .into(),
                ));
            }
            builder = builder
                .with_execution_providers([cuda.build().error_on_failure()])
                .map_err(|e| model_err(path, e))?;
        }
        let session = builder
            .commit_from_file(path)
            .map_err(|e| model_err(path, format!("ONNX Runtime cannot load it (not an ONNX model?): {e}")))?;
        let mut inputs = Vec::new();
        for input in session.inputs() {
            let name = input.name().to_string();
            match input.dtype() {
                ort::value::ValueType::Tensor { ty: ort::value::TensorElementType::Float32, shape, .. } => inputs.push((name, shape.to_vec())),
                other => return Err(model_err(path, format!("input '{name}' must be a float32 tensor, is {other:?}"))),
            }
        }
        if inputs.is_empty() {
            return Err(model_err(path, "the model has no input"));
        }
        let names: Vec<String> = session.outputs().iter().map(|o| o.name().to_string()).collect();
        for req in required_outputs {
            if !names.iter().any(|n| n == req) {
                return Err(model_err(path, format!("model has no output '{req}' (outputs: {})", names.join(", "))));
            }
        }
        Ok(OnnxSession { session, path: path.to_path_buf(), inputs, outputs: names, profiling: profile.is_some() })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The first input's declared shape (-1 for dynamic dimensions).
    pub fn input_shape(&self) -> &[i64] {
        &self.inputs[0].1
    }

    /// Every input's name and declared shape, in the graph's order.
    pub fn inputs(&self) -> &[(String, Vec<i64>)] {
        &self.inputs
    }

    pub fn output_names(&self) -> &[String] {
        &self.outputs
    }

    /// A custom metadata value of the model (`metadata_props`).
    pub fn metadata(&self, key: &str) -> Result<Option<String>> {
        let meta = self.session.metadata().map_err(|e| model_err(&self.path, e))?;
        Ok(meta.custom(key))
    }

    /// Runs the model on `input` of `shape` (its first input), copying each requested output
    /// into its buffer (which must have exactly the output's element count).
    pub fn run(&mut self, input: &[f32], shape: &[usize], outputs: &mut [(&str, &mut [f32])]) -> Result<()> {
        let name = self.inputs[0].0.clone();
        self.run_inputs(&[(&name, input, shape)], outputs)
    }

    /// [`Self::run`] with every input named.
    pub fn run_inputs(&mut self, inputs: &[Input], outputs: &mut [(&str, &mut [f32])]) -> Result<()> {
        let mut values = Vec::with_capacity(inputs.len());
        for &(name, data, shape) in inputs {
            let tensor = TensorRef::from_array_view((shape.to_vec(), data)).map_err(|e| model_err(&self.path, format!("input '{name}': {e}")))?;
            values.push((std::borrow::Cow::Borrowed(name), ort::session::SessionInputValue::from(tensor)));
        }
        let result = self
            .session
            .run(values)
            .map_err(|e| model_err(&self.path, format!("inference failed: {e}")))?;
        for (name, buf) in outputs.iter_mut() {
            let value = result.get(*name).ok_or_else(|| model_err(&self.path, format!("no output '{name}'")))?;
            let (_, data) = value
                .try_extract_tensor::<f32>()
                .map_err(|e| model_err(&self.path, format!("output '{name}': {e}")))?;
            if data.len() != buf.len() {
                return Err(model_err(
                    &self.path,
                    format!("output '{name}' has {} values, expected {}", data.len(), buf.len()),
                ));
            }
            buf.copy_from_slice(data);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_that_is_not_onnx_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("model.onnx");
        std::fs::write(&p, b"this is not a protobuf").unwrap();
        let err = OnnxSession::open(&p, &RuntimeOptions::default(), &["probs"]).err().expect("must fail").to_string();
        assert!(err.contains("model.onnx") && err.contains("cannot load"), "{err}");
        let err = OnnxSession::open(&dir.path().join("none.onnx"), &RuntimeOptions::default(), &[])
            .err()
            .expect("must fail")
            .to_string();
        assert!(err.contains("does not exist"), "{err}");
    }

    #[test]
    fn explicit_missing_dylib_is_named() {
        let err = find_dylib(Some(Path::new("/nonexistent/libonnxruntime.so"))).unwrap_err().to_string();
        assert!(err.contains("/nonexistent/libonnxruntime.so"), "{err}");
    }
}
