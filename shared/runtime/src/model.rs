//! A loaded DROW model: an ONNX Runtime session whose metadata ([`drow_core::model::ModelMeta`])
//! is read and checked against its input signature, running one scan's (or a batch's) cutouts.

use crate::runtime::{OnnxSession, RuntimeOptions};
use drow_core::model::{ModelMeta, METADATA_KEY, OUTPUT_PROBS, OUTPUT_VOTES};
use drow_core::{Error, Result};
use std::path::Path;

/// A loaded DROW model: session + metadata, running one scan's (or a batch's) cutouts.
pub struct DrowModel {
    session: OnnxSession,
    meta: ModelMeta,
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
        Ok(DrowModel { session, meta })
    }

    pub fn meta(&self) -> &ModelMeta {
        &self.meta
    }

    pub fn path(&self) -> &Path {
        self.session.path()
    }

    /// Runs `n` cutouts (`n * T * samples` floats), writing `n * 4` probabilities and
    /// `n * 2` votes.
    pub fn infer(&mut self, cutouts: &[f32], n: usize, probs: &mut [f32], votes: &mut [f32]) -> Result<()> {
        let (t, s) = (self.meta.cutout.time_steps, self.meta.cutout.samples);
        if cutouts.len() != n * t * s {
            return Err(Error::Invalid(format!(
                "{}: input has {} values, expected {n} x {t} x {s} = {}",
                self.path().display(),
                cutouts.len(),
                n * t * s
            )));
        }
        self.session.run(cutouts, &[n, t, s], &mut [(OUTPUT_PROBS, probs), (OUTPUT_VOTES, votes)])
    }
}

