//! A loaded DROW model: an ONNX Runtime session whose metadata ([`drow_core::model::ModelMeta`])
//! is read and checked against its input signature, running one scan's (or a batch's) cutouts.
//! A DR-SPAAM model ([`drow_core::model::MemorySpec`]) keeps its per-beam feature memory here,
//! from one call to the next: every call is the sensor's next scan. A model with a screening
//! network ([`drow_core::gate::ScreenSpec`]) loads it beside itself and runs it first.

use crate::runtime::{OnnxSession, RuntimeOptions};
use drow_core::gate::{BeamGate, GateChoice, GateCount, ScreenChoice, ScreenSpec, GATED_PROBS};
use drow_core::model::{resolve_model_path, MemorySpec, ModelMeta, INPUT_CUTOUTS, INPUT_MEMORY, INPUT_MEMORY_VALID, METADATA_KEY, OUTPUT_MEMORY, OUTPUT_PROBS, OUTPUT_VOTES};
use drow_core::{Error, Result};
use std::path::{Path, PathBuf};

/// A loaded DROW model: session + metadata, running one scan's (or a batch's) cutouts, through
/// the model's beam gate and screening network ([`drow_core::gate`]) where it has them.
pub struct DrowModel {
    session: OnnxSession,
    meta: ModelMeta,
    /// What it was opened with (its screening network opens with the same).
    opts: RuntimeOptions,
    gate: Option<BeamGate>,
    screen: Option<Screen>,
    count: GateCount,
    /// The gated beams' indices and their compacted cutouts and outputs, kept between scans.
    passed: Vec<usize>,
    compact: Compact,
    memory: Option<Memory>,
}

/// A screening network in use: the model, its threshold, and its buffers.
struct Screen {
    model: Box<DrowModel>,
    spec: ScreenSpec,
    path: PathBuf,
    /// The screened beams' cutouts (their last `T` scans, the screen's own `T`) and outputs.
    compact: Compact,
}

/// Some beams' cutouts gathered into one smaller batch, and the network's outputs on it; the
/// buffers are kept between scans.
#[derive(Default)]
struct Compact {
    cutouts: Vec<f32>,
    probs: Vec<f32>,
    votes: Vec<f32>,
}

impl Compact {
    /// Gathers `beams` of the cutouts (`per_beam` values each, of which the values from `skip`
    /// on), runs `network` on them as one batch (`(cutouts, beams, probs, votes)`), and
    /// scatters its outputs into their places in `probs` and `votes`.
    #[allow(clippy::too_many_arguments)]
    fn run(
        &mut self,
        cutouts: &[f32],
        per_beam: usize,
        skip: usize,
        beams: &[usize],
        probs: &mut [f32],
        votes: &mut [f32],
        network: impl FnOnce(&[f32], usize, &mut [f32], &mut [f32]) -> Result<()>,
    ) -> Result<()> {
        let m = beams.len();
        if m == 0 {
            return Ok(());
        }
        self.cutouts.clear();
        for &i in beams {
            self.cutouts.extend_from_slice(&cutouts[i * per_beam + skip..(i + 1) * per_beam]);
        }
        self.probs.resize(m * 4, 0.0);
        self.votes.resize(m * 2, 0.0);
        network(&self.cutouts, m, &mut self.probs, &mut self.votes)?;
        for (k, &i) in beams.iter().enumerate() {
            probs[i * 4..i * 4 + 4].copy_from_slice(&self.probs[k * 4..k * 4 + 4]);
            votes[i * 2..i * 2 + 2].copy_from_slice(&self.votes[k * 2..k * 2 + 2]);
        }
        Ok(())
    }
}

impl Screen {
    /// Opens the screen at `path` for the model `main` (of file `main_path`): refused when it
    /// keeps a memory, or cannot read the model's cutouts. Its own gate and screen are not used.
    /// `source` says who named it (the metadata, the command line), for the errors.
    fn open(path: PathBuf, spec: ScreenSpec, source: &str, main: &ModelMeta, main_path: &Path, opts: &RuntimeOptions) -> Result<Self> {
        let named = |msg: String| Error::Invalid(format!("{}: screening network {} ({source}): {msg}", main_path.display(), path.display()));
        spec.validate().map_err(named)?;
        if !path.exists() {
            return Err(named("the file does not exist".into()));
        }
        if main.memory.is_some() {
            return Err(named("a DR-SPAAM model keeps every beam's memory, so it runs without a screening network (--screen off)".into()));
        }
        let mut model = DrowModel::open(&path, opts)?;
        if model.memory.is_some() {
            return Err(named("a DR-SPAAM model cannot screen: its memory needs every beam of every scan".into()));
        }
        ScreenSpec::check_cutouts(&main.cutout, &model.meta.cutout).map_err(named)?;
        model.gate = None;
        Ok(Screen { model: Box::new(model), spec, path, compact: Compact::default() })
    }

    /// Runs the screen on `beams` of the `[n, t, s]` `cutouts`, writes its outputs for them
    /// into `probs` and `votes`, and keeps in `beams` those that go on to the full network.
    fn run(&mut self, cutouts: &[f32], t: usize, s: usize, beams: &mut Vec<usize>, probs: &mut [f32], votes: &mut [f32]) -> Result<()> {
        let skip = (t - self.model.meta.cutout.time_steps) * s;
        let model = &mut self.model;
        self.compact.run(cutouts, t * s, skip, beams, probs, votes, |x, m, p, v| model.infer(x, m, p, v))?;
        let mut k = 0;
        beams.retain(|_| {
            k += 1;
            self.spec.passes(&self.compact.probs[(k - 1) * 4..k * 4])
        });
        Ok(())
    }
}

/// A DR-SPAAM model's memory between scans.
struct Memory {
    spec: MemorySpec,
    /// The last scan's `memory_out` (`beams x per_beam` floats), and the buffer of the next.
    state: Vec<f32>,
    next: Vec<f32>,
    /// Beams of the scans it was built from; `None`: empty (the next scan starts it).
    beams: Option<usize>,
}

impl DrowModel {
    /// Loads `path`, reads and checks its metadata against its input signature, and opens the
    /// screening network its metadata names (beside it).
    pub fn load(path: &Path, opts: &RuntimeOptions) -> Result<Self> {
        let mut model = Self::open(path, opts)?;
        if let Some(spec) = model.meta.screen.clone() {
            let beside = path.parent().unwrap_or(Path::new("")).join(&spec.model);
            model.screen = Some(Screen::open(beside, spec, "named in the model's metadata, beside it", &model.meta, path, opts)?);
        }
        Ok(model)
    }

    /// The model alone, without the screening network its metadata may name.
    fn open(path: &Path, opts: &RuntimeOptions) -> Result<Self> {
        let session = OnnxSession::open(path, opts, &[OUTPUT_PROBS, OUTPUT_VOTES])?;
        let meta = ModelMeta::from_metadata(session.metadata(METADATA_KEY)?.as_deref(), path)?;
        let (t, s) = (meta.cutout.time_steps as i64, meta.cutout.samples as i64);
        // The inputs the metadata implies: DR-SPAAM's three, else the cutouts alone.
        let expect: Vec<(&str, Vec<i64>)> = match &meta.memory {
            Some(m) => vec![(INPUT_CUTOUTS, vec![-1, 1, s]), (INPUT_MEMORY, vec![-1, m.channels as i64, 1, m.samples as i64]), (INPUT_MEMORY_VALID, vec![1])],
            None => vec![(session.inputs()[0].0.as_str(), vec![-1, t, s])],
        };
        let found: Vec<(&str, &[i64])> = session.inputs().iter().map(|(n, sh)| (n.as_str(), sh.as_slice())).collect();
        let fits = found.len() == expect.len()
            && expect.iter().all(|(name, shape)| found.iter().any(|(n, sh)| n == name && sh.len() == shape.len() && sh.iter().zip(shape).all(|(a, b)| a == b || (*b == -1))));
        if !fits {
            return Err(Error::format(path, format!("input signature {found:?} disagrees with its metadata {expect:?} (-1: any number of beams)")));
        }
        if meta.memory.is_some() && !session.output_names().iter().any(|n| n == OUTPUT_MEMORY) {
            return Err(Error::format(path, format!("a DR-SPAAM model needs the output '{OUTPUT_MEMORY}'")));
        }
        let gate = meta.gate.clone();
        let memory = meta.memory.clone().map(|spec| Memory { spec, state: Vec::new(), next: Vec::new(), beams: None });
        Ok(DrowModel { session, meta, opts: opts.clone(), gate, screen: None, count: GateCount::default(), passed: Vec::new(), compact: Compact::default(), memory })
    }

    /// Whether the model keeps a memory between calls (DR-SPAAM): each call must then be the
    /// next scan of one sensor, and [`Self::reset_memory`] starts a new sequence.
    pub fn has_memory(&self) -> bool {
        self.memory.is_some()
    }

    /// Forgets the memory (a new sequence, a gap in the scans): the next scan starts it afresh.
    pub fn reset_memory(&mut self) {
        if let Some(m) = &mut self.memory {
            m.beams = None;
        }
    }

    /// Replaces the model's own gate (`None`: every beam is evaluated).
    pub fn set_gate(&mut self, gate: Option<BeamGate>) -> Result<()> {
        if let Some(g) = &gate {
            g.validate(&self.meta.cutout).map_err(|e| Error::Invalid(format!("{}: {e}", self.path().display())))?;
            if self.memory.is_some() {
                return Err(Error::Invalid(format!("{}: a DR-SPAAM model keeps every beam's memory, so it runs without a beam gate (--gate off)", self.path().display())));
            }
        }
        self.gate = gate;
        Ok(())
    }

    /// The gate in use.
    pub fn gate(&self) -> Option<&BeamGate> {
        self.gate.as_ref()
    }

    /// Replaces the screening network: `spec.model` names a file (or a shipped model) as on
    /// the command line; `None` runs the model's own network on every beam the gate passes.
    pub fn set_screen(&mut self, spec: Option<ScreenSpec>) -> Result<()> {
        self.screen = match spec {
            Some(spec) => Some(Screen::open(resolve_model_path(&spec.model), spec, "--screen", &self.meta, self.path(), &self.opts)?),
            None => None,
        };
        Ok(())
    }

    /// The screening network in use: its file and threshold.
    pub fn screen(&self) -> Option<(&Path, &ScreenSpec)> {
        self.screen.as_ref().map(|s| (s.path.as_path(), &s.spec))
    }

    /// Beams seen, beams the network evaluated and beams its screen ran on since the model
    /// was loaded.
    pub fn gate_count(&self) -> GateCount {
        self.count
    }

    pub fn meta(&self) -> &ModelMeta {
        &self.meta
    }

    pub fn path(&self) -> &Path {
        self.session.path()
    }

    /// Runs `n` cutouts (`n * T * samples` floats), writing `n * 4` probabilities and
    /// `n * 2` votes. With a gate only the beams it passes go through the network, as one
    /// smaller batch; the others get [`GATED_PROBS`] and a zero vote. With a screen the beams
    /// the gate passes go through it first, and on to the network only where it sees
    /// foreground; the others keep the screen's outputs.
    pub fn infer(&mut self, cutouts: &[f32], n: usize, probs: &mut [f32], votes: &mut [f32]) -> Result<()> {
        let (t, s) = (self.meta.cutout.time_steps, self.meta.cutout.samples);
        if cutouts.len() != n * t * s || probs.len() != n * 4 || votes.len() != n * 2 {
            return Err(Error::Invalid(format!(
                "{}: input has {} values, expected {n} x {t} x {s} = {}, for {} probabilities and {} votes",
                self.path().display(),
                cutouts.len(),
                n * t * s,
                probs.len(),
                votes.len()
            )));
        }
        self.count.beams += n as u64;
        if let Some(memory) = &mut self.memory {
            // A memory model never has a gate or a screen (set_gate, Screen::open).
            self.count.evaluated += n as u64;
            return infer_with_memory(&mut self.session, memory, cutouts, n, s, probs, votes);
        }
        if self.gate.is_none() && self.screen.is_none() {
            self.count.evaluated += n as u64;
            return self.session.run(cutouts, &[n, t, s], &mut [(OUTPUT_PROBS, probs), (OUTPUT_VOTES, votes)]);
        }
        // The beams the gate passes (all without one); the screen, where there is one, gives
        // them its outputs and keeps those that go on; every beam left is one run as is.
        match &self.gate {
            Some(gate) => gate.select(cutouts, &self.meta.cutout, &mut self.passed),
            None => {
                self.passed.clear();
                self.passed.extend(0..n);
            }
        }
        for p in probs.chunks_exact_mut(4) {
            p.copy_from_slice(&GATED_PROBS);
        }
        votes.fill(0.0);
        if let Some(screen) = &mut self.screen {
            self.count.screened += self.passed.len() as u64;
            screen.run(cutouts, t, s, &mut self.passed, probs, votes)?;
        }
        let m = self.passed.len();
        self.count.evaluated += m as u64;
        if m == n {
            return self.session.run(cutouts, &[n, t, s], &mut [(OUTPUT_PROBS, probs), (OUTPUT_VOTES, votes)]);
        }
        let session = &mut self.session;
        self.compact.run(cutouts, t * s, 0, &self.passed, probs, votes, |x, m, p, v| {
            session.run(x, &[m, t, s], &mut [(OUTPUT_PROBS, p), (OUTPUT_VOTES, v)])
        })
    }
}

/// One DR-SPAAM step: the scan's cutouts with the memory of the scans before (none for the
/// first scan, or after a change of beam count), which its output replaces.
fn infer_with_memory(session: &mut OnnxSession, memory: &mut Memory, cutouts: &[f32], n: usize, s: usize, probs: &mut [f32], votes: &mut [f32]) -> Result<()> {
    let per_beam = memory.spec.per_beam();
    let valid = memory.beams == Some(n);
    if !valid {
        memory.state.clear();
        memory.state.resize(n * per_beam, 0.0);
    }
    memory.next.resize(n * per_beam, 0.0);
    let memory_shape = [n, memory.spec.channels, 1, memory.spec.samples];
    let flag = [if valid { 1.0 } else { 0.0 }];
    session.run_inputs(
        &[(INPUT_CUTOUTS, cutouts, &[n, 1, s]), (INPUT_MEMORY, &memory.state, &memory_shape), (INPUT_MEMORY_VALID, &flag, &[1])],
        &mut [(OUTPUT_PROBS, probs), (OUTPUT_VOTES, votes), (OUTPUT_MEMORY, &mut memory.next)],
    )?;
    std::mem::swap(&mut memory.state, &mut memory.next);
    memory.beams = Some(n);
    Ok(())
}

/// `--gate`, shared by the commands that run a model.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct GateArgs {
    /// Beam gate (drow_core::gate): `model` uses the model's own (every beam where it has
    /// none), `off` evaluates every beam, `STEP_M,WIDTH_M[,STRIDE]` evaluates only the beams
    /// whose surface (bounded by depth steps of STEP_M) is narrower than WIDTH_M (and of those
    /// every STRIDE-th).
    #[arg(long, value_name = "model|off|STEP_M,WIDTH_M[,STRIDE]", default_value = "model")]
    pub gate: GateChoice,
    /// Screening network (drow_core::gate::ScreenSpec): `model` uses the model's own (none
    /// where it has none), `off` runs without, `M.onnx,MIN_FG` screens with the model M (a file
    /// or a shipped name): the model's own network runs only on the beams to which M gives a
    /// foreground probability of at least MIN_FG, the others keep M's outputs.
    #[arg(long, value_name = "model|off|M.onnx,MIN_FG", default_value = "model")]
    pub screen: ScreenChoice,
}

impl GateArgs {
    /// Sets the chosen gate and screen on `model`.
    pub fn apply(&self, model: &mut DrowModel) -> Result<()> {
        let gate = self.gate.resolve(model.meta().gate.as_ref());
        model.set_gate(gate)?;
        match &self.screen {
            ScreenChoice::Model => Ok(()),
            ScreenChoice::Off => model.set_screen(None),
            ScreenChoice::Screen(spec) => model.set_screen(Some(spec.clone())),
        }
    }

    /// How the gate and screen in use read in a log line.
    pub fn describe(model: &DrowModel) -> String {
        let gate = model.gate().map_or_else(|| "beam gate off".to_string(), |g| format!("beam gate {},{},{}", g.min_step_m, g.max_width_m, g.stride));
        match model.screen() {
            Some((path, spec)) => format!("{gate}, screen {} at foreground {}", path.display(), spec.min_foreground),
            None => gate,
        }
    }
}
