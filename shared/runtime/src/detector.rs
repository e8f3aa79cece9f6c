//! The offline detector: cutouts -> ONNX Runtime -> joint voting in one process, through the
//! same library code the services run (one stage each). `drow detect` and `drow tune-voting`
//! use it.

use crate::model::DrowModel;
use drow_core::cutout::CutoutBuilder;
use drow_core::dataset::Sequence;
use drow_core::error::Result;
use drow_core::voting::{window_votes_to_xy, StaticScene, StaticSceneParams, VoteDetection, Voter, VotingParams};

/// Network outputs of one scan: `[N][4]` probabilities and `[N][2]` window-frame votes.
#[derive(Clone, Debug, Default)]
pub struct Prediction {
    pub probs: Vec<[f32; 4]>,
    pub votes: Vec<[f32; 2]>,
}

/// Runs a model over sequences; buffers are reused from scan to scan.
pub struct Detector {
    model: DrowModel,
    voter: Voter,
    static_scene: Option<StaticSceneParams>,
    cutouts: Vec<f32>,
    probs: Vec<f32>,
    votes: Vec<f32>,
    xy: Vec<[f64; 2]>,
    /// A memory model's (DR-SPAAM's) place: the sequence (name, scans) and the next row its
    /// memory has not seen yet.
    fed: Option<((String, usize), usize)>,
}

impl Detector {
    /// A detector with the model's own voting parameters, or `voting` instead, for the
    /// model's gate as it is now (its stride scales the vote support,
    /// [`VotingParams::for_stride`]).
    pub fn new(model: DrowModel, voting: Option<VotingParams>) -> Result<Self> {
        let stride = model.gate().map_or(1, |g| g.stride);
        let params = voting.unwrap_or_else(|| model.meta().voting.clone()).for_stride(stride);
        Ok(Detector { voter: Voter::new(params)?, static_scene: None, model, cutouts: Vec::new(), probs: Vec::new(), votes: Vec::new(), xy: Vec::new(), fed: None })
    }

    /// Adds static-scene suppression ([`drow_core::voting::static_scene`]) after the voting.
    pub fn with_static_scene(mut self, params: StaticSceneParams) -> Result<Self> {
        StaticScene::new(params.clone())?;
        self.static_scene = Some(params);
        Ok(self)
    }

    pub fn model(&self) -> &DrowModel {
        &self.model
    }

    pub fn voting(&self) -> &VotingParams {
        self.voter.params()
    }

    /// A cutout builder for this model and the sequence's sensor.
    pub fn builder_for(&self, seq: &Sequence) -> Result<CutoutBuilder> {
        CutoutBuilder::new(&self.model.meta().cutout, &seq.sensor)
    }

    /// The network's outputs for csv row `row` of `seq`. A memory model (DR-SPAAM) sees every
    /// scan of the sequence up to `row`, in order, as it would live: the rows since the last
    /// call (or from the sequence's start, for another sequence or an earlier row) run first.
    pub fn predict_row(&mut self, builder: &mut CutoutBuilder, seq: &Sequence, row: usize, out: &mut Prediction) -> Result<()> {
        if self.model.has_memory() {
            let key = (seq.name.clone(), seq.scans.len());
            let start = match &self.fed {
                Some((k, next)) if *k == key && *next <= row => *next,
                _ => {
                    self.model.reset_memory();
                    0
                }
            };
            for r in start..row {
                self.run_row(builder, seq, r)?;
            }
            self.fed = Some((key, row + 1));
        }
        self.run_row(builder, seq, row)?;
        out.probs.clear();
        out.probs.extend(self.probs.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]));
        out.votes.clear();
        out.votes.extend(self.votes.chunks_exact(2).map(|c| [c[0], c[1]]));
        Ok(())
    }

    fn run_row(&mut self, builder: &mut CutoutBuilder, seq: &Sequence, row: usize) -> Result<()> {
        let n = seq.sensor.n_beams;
        self.cutouts.resize(builder.output_len(), 0.0);
        builder.sequence_row_into(seq, row, &mut self.cutouts)?;
        self.probs.resize(n * 4, 0.0);
        self.votes.resize(n * 2, 0.0);
        self.model.infer(&self.cutouts, n, &mut self.probs, &mut self.votes)
    }

    /// The cutouts of the last [`Self::predict_row`], `[n, T, samples]`.
    pub fn cutouts(&self) -> &[f32] {
        &self.cutouts
    }

    /// Joint (or split) voting of one scan's prediction.
    pub fn vote(&mut self, seq: &Sequence, row: usize, pred: &Prediction, out: &mut Vec<VoteDetection>) -> Result<()> {
        window_votes_to_xy(&seq.scans[row].ranges, &seq.sensor, &pred.votes, &mut self.xy)?;
        self.voter.vote_into(&pred.probs, &self.xy, out)
    }

    /// Detections of the given rows of `seq`, in row order, as JSON-lines records. With
    /// static-scene suppression every earlier row of the sequence feeds its history, so a
    /// row's detections do not depend on which other rows are asked for.
    pub fn detect_rows(&mut self, seq: &Sequence, rows: &[usize]) -> Result<Vec<drow_core::detections::Detection>> {
        let mut builder = self.builder_for(seq)?;
        let mut scene = self.static_scene.clone().map(StaticScene::new).transpose()?;
        let mut fed = 0;
        let mut pred = Prediction::default();
        let mut dets = Vec::new();
        let mut out = Vec::new();
        for &row in rows {
            self.predict_row(&mut builder, seq, row, &mut pred)?;
            self.vote(seq, row, &pred, &mut dets)?;
            if let Some(scene) = scene.as_mut() {
                if row < fed {
                    return Err(drow_core::error::Error::Invalid(format!("{}: static-scene suppression needs rows in order (row {row} after {})", seq.name, fed - 1)));
                }
                // The rows between feed the history only.
                for r in fed..=row {
                    let scan = &seq.scans[r];
                    let of_row: &mut [VoteDetection] = if r == row { &mut dets } else { &mut [] };
                    scene.apply(&seq.sensor, scan.time, seq.pose_at(r), &scan.ranges, of_row)?;
                }
                fed = row + 1;
            }
            let stamp = seq.scans[row].seq;
            out.extend(dets.iter().map(|d| d.to_detection(&seq.name, stamp)));
        }
        Ok(out)
    }
}
