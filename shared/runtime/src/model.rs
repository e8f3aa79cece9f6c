//! A loaded DROW model: an ONNX Runtime session whose metadata ([`drow_core::model::ModelMeta`])
//! is read and checked against its input signature, running one scan's (or a batch's) cutouts.

use crate::runtime::{OnnxSession, RuntimeOptions};
use drow_core::gate::{BeamGate, GateChoice, GateCount, GATED_PROBS};
use drow_core::model::{ModelMeta, METADATA_KEY, OUTPUT_PROBS, OUTPUT_VOTES};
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
}

impl DrowModel {
    /// Loads `path`, reads and checks its metadata against its input signature.
    pub fn load(path: &Path, opts: &RuntimeOptions) -> Result<Self> {
        let session = OnnxSession::open(path, opts, &[OUTPUT_PROBS, OUTPUT_VOTES])?;
        let meta = ModelMeta::from_metadata(session.metadata(METADATA_KEY)?.as_deref(), path)?;
        let shape = session.input_shape();
        let expect = [meta.cutout.time_steps as i64, meta.cutout.samples as i64];
        if shape.len() != 3 || shape[1..] != expect {
            return Err(Error::format(
                path,
                format!("input shape {shape:?} disagrees with its metadata [N, {}, {}]", expect[0], expect[1]),
            ));
        }
        let gate = meta.gate.clone();
        Ok(DrowModel { session, meta, gate, count: GateCount::default(), passed: Vec::new(), compact: Vec::new(), compact_probs: Vec::new(), compact_votes: Vec::new() })
    }

    /// Replaces the model's own gate (`None`: every beam is evaluated).
    pub fn set_gate(&mut self, gate: Option<BeamGate>) -> Result<()> {
        if let Some(g) = &gate {
            g.validate(&self.meta.cutout).map_err(|e| Error::Invalid(format!("{}: {e}", self.path().display())))?;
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
