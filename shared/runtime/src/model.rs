//! A loaded DROW model: an ONNX Runtime session whose metadata ([`drow_core::model::ModelMeta`])
//! is read and checked against its input signature, running one scan's (or a batch's) cutouts.
//! A DR-SPAAM model ([`drow_core::model::MemorySpec`]) keeps its per-beam feature memory here,
//! from one call to the next: every call is the sensor's next scan.

use crate::runtime::{OnnxSession, RuntimeOptions};
use drow_core::gate::{BeamGate, GateChoice, GateCount, GATED_PROBS};
use drow_core::model::{MemorySpec, ModelMeta, INPUT_CUTOUTS, INPUT_MEMORY, INPUT_MEMORY_VALID, METADATA_KEY, OUTPUT_MEMORY, OUTPUT_PROBS, OUTPUT_VOTES};
use drow_core::{Error, Result};
use std::path::Path;

/// A loaded DROW model: session + metadata, running one scan's (or a batch's) cutouts, through
/// the model's beam gate ([`drow_core::gate`]) where it has one.
pub struct DrowModel {
    session: OnnxSession,
    meta: ModelMeta,
    gate: Option<BeamGate>,
    count: GateCount,
    /// The gated beams' indices and their compacted cutouts and outputs, kept between scans.
    passed: Vec<usize>,
    compact: Vec<f32>,
    compact_probs: Vec<f32>,
    compact_votes: Vec<f32>,
    memory: Option<Memory>,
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
    /// Loads `path`, reads and checks its metadata against its input signature.
    pub fn load(path: &Path, opts: &RuntimeOptions) -> Result<Self> {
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
        Ok(DrowModel { session, meta, gate, count: GateCount::default(), passed: Vec::new(), compact: Vec::new(), compact_probs: Vec::new(), compact_votes: Vec::new(), memory })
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

    /// Beams seen and beams the network evaluated since the model was loaded.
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
    /// smaller batch; the others get [`GATED_PROBS`] and a zero vote.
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
        // The beams the gate passes (all without one); every beam passed is one run as is.
        let m = match &self.gate {
            Some(gate) => {
                gate.select(cutouts, &self.meta.cutout, &mut self.passed);
                self.passed.len()
            }
            None => n,
        };
        self.count.beams += n as u64;
        self.count.evaluated += m as u64;
        if let Some(memory) = &mut self.memory {
            return infer_with_memory(&mut self.session, memory, cutouts, n, s, probs, votes);
        }
        if m == n {
            return self.session.run(cutouts, &[n, t, s], &mut [(OUTPUT_PROBS, probs), (OUTPUT_VOTES, votes)]);
        }
        let per_beam = t * s;
        self.compact.clear();
        for &i in &self.passed {
            self.compact.extend_from_slice(&cutouts[i * per_beam..(i + 1) * per_beam]);
        }
        for p in probs.chunks_exact_mut(4) {
            p.copy_from_slice(&GATED_PROBS);
        }
        votes.fill(0.0);
        if m == 0 {
            return Ok(());
        }
        self.compact_probs.resize(m * 4, 0.0);
        self.compact_votes.resize(m * 2, 0.0);
        self.session.run(&self.compact, &[m, t, s], &mut [(OUTPUT_PROBS, &mut self.compact_probs), (OUTPUT_VOTES, &mut self.compact_votes)])?;
        for (k, &i) in self.passed.iter().enumerate() {
            probs[i * 4..i * 4 + 4].copy_from_slice(&self.compact_probs[k * 4..k * 4 + 4]);
            votes[i * 2..i * 2 + 2].copy_from_slice(&self.compact_votes[k * 2..k * 2 + 2]);
        }
        Ok(())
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
}

impl GateArgs {
    /// Sets the chosen gate on `model`.
    pub fn apply(&self, model: &mut DrowModel) -> Result<()> {
        let gate = self.gate.resolve(model.meta().gate.as_ref());
        model.set_gate(gate)
    }
}
