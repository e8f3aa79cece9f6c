//! Voting-parameter tuning — the paper's section "Voting": the post-processing parameters
//! (blur, grid bin size, vote collection radius, vote threshold, class weights) were tuned on
//! the validation set with hyperopt, maximising the sum of the per-class AUCs. The search
//! here also covers the vote support ([`VotingParams::support_votes`], not in the paper),
//! starting from the paper's 0.
//!
//! The network is run once per labelled frame ([`FrameCache`]: its probabilities and global
//! vote positions do not depend on the voting parameters); every trial then only votes and
//! evaluates. The search ([`tune`]) is seeded and deterministic:
//! 1. the starting parameters (usually the model's own) are scored first, so the result is
//!    never worse than them;
//! 2. random search: `trials * random_fraction` points drawn uniformly from the
//!    [`SearchSpace`] (log-uniform for the scale parameters);
//! 3. local refinement of the best point: Gaussian steps in the unit cube (every coordinate,
//!    `step` 0.15 at first), a step that does not improve counts as a miss, and after
//!    [`REFINE_PATIENCE`] misses in a row the step halves (down to 0.01).
//!
//! A trial's score ([`Objective`]) is the sum over the classes that have labels of their AUC
//! at the matching radius (a class with labels but no detections scores 0), by default plus
//! the class-agnostic AUC: the per-class sum alone (the paper's objective) cannot see a
//! class weight so low that it ruins the ranking across classes, and it took one model to
//! person weight 0.06 (agnostic AUC 66 -> 55). Mode, split NMS radius and grid extent are
//! kept from the starting parameters.
//!
//! The searched class weights are scaled so that the largest is 1. One common factor on all
//! three changes no ranking (every vote, grid cell and detection score scales with it; the
//! vote threshold is searched on its own), only the size of the published probabilities,
//! which a consumer thresholds: the largest factor keeps them as large as they can be.

use crate::detector::{Detector, Prediction};
use drow_core::dataset::{Class, Sequence};
use drow_core::detections::Detection;
use drow_core::error::{Error, Result};
use drow_core::eval::{evaluate, EvalReport, Scope};
use drow_core::gate::{BeamGate, ScreenSpec, GATED_PROBS};
use drow_core::voting::{window_votes_to_xy, Voter, VotingParams};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// Misses in a row before the refinement step halves.
pub const REFINE_PATIENCE: usize = 6;
const FOREGROUND: [Class; 3] = [Class::Wheelchair, Class::Walker, Class::Person];
const DIMS: usize = 9;

/// The network's outputs on one labelled frame, ready for voting.
#[derive(Clone, Debug)]
pub struct CachedFrame {
    /// Index into the cache's sequences.
    pub sequence: usize,
    /// The scan's `seq` column.
    pub seq: u64,
    /// Per-beam softmax outputs `[bg, wc, wa, wp]`.
    pub probs: Vec<[f32; 4]>,
    /// Per-beam global DROW x/y vote positions.
    pub xy: Vec<[f64; 2]>,
    /// Per beam its current-scan window (`samples` values each), what the beam gate decides by.
    pub windows: Vec<f32>,
}

/// Every labelled frame of some sequences with the network's outputs on it.
pub struct FrameCache<'a> {
    sequences: &'a [Sequence],
    frames: Vec<CachedFrame>,
    /// Values per window and the window's width, metres.
    samples: usize,
    width_m: f64,
}

impl<'a> FrameCache<'a> {
    /// Runs `detector`'s network on every labelled frame of `sequences`.
    pub fn predict(detector: &mut Detector, sequences: &'a [Sequence]) -> Result<Self> {
        let mut frames = Vec::new();
        let mut pred = Prediction::default();
        for (si, seq) in sequences.iter().enumerate() {
            let mut builder = detector.builder_for(seq)?;
            let cutout = detector.model().meta().cutout.clone();
            for row in seq.labelled_rows() {
                detector.predict_row(&mut builder, seq, row, &mut pred)?;
                let mut xy = Vec::new();
                window_votes_to_xy(&seq.scans[row].ranges, &seq.sensor, &pred.votes, &mut xy)?;
                let (t, s) = (cutout.time_steps, cutout.samples);
                let windows = detector.cutouts().chunks_exact(t * s).flat_map(|beam| &beam[(t - 1) * s..]).copied().collect();
                frames.push(CachedFrame { sequence: si, seq: seq.scans[row].seq, probs: std::mem::take(&mut pred.probs), xy, windows });
            }
        }
        let cutout = &detector.model().meta().cutout;
        Self::from_frames(sequences, frames, cutout.samples, cutout.width_m)
    }

    /// A cache of frames computed elsewhere; each must name a sequence of `sequences` and
    /// have as many probabilities as vote positions, and a window of `samples` values
    /// spanning `width_m` for each.
    pub fn from_frames(sequences: &'a [Sequence], frames: Vec<CachedFrame>, samples: usize, width_m: f64) -> Result<Self> {
        for (i, f) in frames.iter().enumerate() {
            if f.sequence >= sequences.len() || f.probs.len() != f.xy.len() || f.windows.len() != f.xy.len() * samples {
                return Err(Error::Invalid(format!(
                    "cached frame {i}: sequence index {} of {}, {} probabilities and {} window values for {} votes of {samples} samples",
                    f.sequence,
                    sequences.len(),
                    f.probs.len(),
                    f.windows.len(),
                    f.xy.len()
                )));
            }
        }
        Ok(FrameCache { sequences, frames, samples, width_m })
    }

    /// The cache as `gate` would have left it: the beams it does not pass get
    /// [`GATED_PROBS`], exactly what [`crate::model::DrowModel::infer`] gives them (their vote
    /// positions no longer matter: the voting drops a vote without foreground). Also returns
    /// the share of beams the gate passes.
    pub fn gated(&self, gate: &BeamGate) -> (FrameCache<'a>, f64) {
        let (mut beams, mut passed) = (0usize, 0usize);
        let frames = self
            .frames
            .iter()
            .map(|f| {
                let mut g = f.clone();
                for (i, (p, window)) in g.probs.iter_mut().zip(f.windows.chunks_exact(self.samples)).enumerate() {
                    beams += 1;
                    if gate.passes_beam(i, window, self.width_m) {
                        passed += 1;
                    } else {
                        *p = GATED_PROBS;
                    }
                }
                g
            })
            .collect();
        let share = if beams == 0 { 1.0 } else { passed as f64 / beams as f64 };
        (FrameCache { frames, ..*self }, share)
    }

    /// The cache as the model with `spec` as its screening network would have left it, given
    /// the screen's outputs on the same frames (`screen`): a beam keeps this cache's outputs
    /// where the screen passes it, else it gets the screen's, exactly what
    /// [`crate::model::DrowModel::infer`] gives it. Also returns the share of beams passed.
    pub fn screened(&self, screen: &FrameCache, spec: &ScreenSpec) -> Result<(FrameCache<'a>, f64)> {
        let aligned = self.frames.len() == screen.frames.len()
            && self.frames.iter().zip(&screen.frames).all(|(a, b)| (a.sequence, a.seq, a.probs.len()) == (b.sequence, b.seq, b.probs.len()));
        if !aligned {
            return Err(Error::Invalid("the screen's outputs are not of the same frames and beams as the model's".into()));
        }
        let (mut beams, mut passed) = (0usize, 0usize);
        let frames = self
            .frames
            .iter()
            .zip(&screen.frames)
            .map(|(f, sf)| {
                let mut g = f.clone();
                for i in 0..g.probs.len() {
                    beams += 1;
                    if spec.passes(&sf.probs[i]) {
                        passed += 1;
                    } else {
                        g.probs[i] = sf.probs[i];
                        g.xy[i] = sf.xy[i];
                    }
                }
                g
            })
            .collect();
        let share = if beams == 0 { 1.0 } else { passed as f64 / beams as f64 };
        Ok((FrameCache { frames, ..*self }, share))
    }

    /// The share of beams whose vote enters `params`' grid (weighted foreground above
    /// `min_thresh`): the least share any gate must pass to lose nothing.
    pub fn voting_share(&self, params: &VotingParams) -> f64 {
        let w = params.class_weights;
        let (mut beams, mut voting) = (0usize, 0usize);
        for p in self.frames.iter().flat_map(|f| &f.probs) {
            beams += 1;
            let foreground = (p[1] as f64 * w[0]) as f32 + (p[2] as f64 * w[1]) as f32 + (p[3] as f64 * w[2]) as f32;
            if foreground as f64 > params.min_thresh {
                voting += 1;
            }
        }
        if beams == 0 {
            1.0
        } else {
            voting as f64 / beams as f64
        }
    }

    /// Cached frames.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether no frame is cached.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Detections of every cached frame with `params`, in frame order; voting is spread over
    /// `threads` threads (contiguous chunks, so the order does not depend on it).
    pub fn detections(&self, params: &VotingParams, threads: usize) -> Result<Vec<Detection>> {
        let chunk = self.frames.len().div_ceil(threads.max(1)).max(1);
        let vote_chunk = |frames: &[CachedFrame]| -> Result<Vec<Detection>> {
            let mut voter = Voter::new(params.clone())?;
            let (mut dets, mut out) = (Vec::new(), Vec::new());
            for f in frames {
                voter.vote_into(&f.probs, &f.xy, &mut dets)?;
                let name = &self.sequences[f.sequence].name;
                out.extend(dets.iter().map(|d| d.to_detection(name, f.seq)));
            }
            Ok(out)
        };
        if threads <= 1 {
            return vote_chunk(&self.frames);
        }
        let parts: Vec<Result<Vec<Detection>>> = std::thread::scope(|s| {
            let handles: Vec<_> = self.frames.chunks(chunk).map(|c| s.spawn(move || vote_chunk(c))).collect();
            handles.into_iter().map(|h| h.join().unwrap_or_else(|_| Err(Error::Invalid("voting thread panicked".into())))).collect()
        });
        let mut all = Vec::new();
        for p in parts {
            all.extend(p?);
        }
        Ok(all)
    }

    /// The full evaluation of `params` at `radii`.
    pub fn report(&self, params: &VotingParams, radii: &[f64], threads: usize) -> Result<EvalReport> {
        evaluate(self.sequences, &self.detections(params, threads)?, radii)
    }

    /// The tuning objective of `params` at `radius`.
    pub fn score(&self, params: &VotingParams, objective: Objective, radius: f64, threads: usize) -> Result<Score> {
        Ok(Score::of(&self.report(params, &[radius], threads)?, objective))
    }
}

/// Gives sequences that share a name (datasets of older versions named `sim_004_sick-s300` in every world) their
/// full prefix as name, so that their detections can be told apart in evaluation; returns
/// how many were renamed.
pub fn disambiguate_names(sequences: &mut [Sequence]) -> usize {
    let mut count = std::collections::HashMap::new();
    for s in sequences.iter() {
        *count.entry(s.name.clone()).or_insert(0usize) += 1;
    }
    let mut renamed = 0;
    for s in sequences.iter_mut().filter(|s| count[&s.name] > 1) {
        s.name = s.prefix.display().to_string();
        renamed += 1;
    }
    renamed
}

/// What a trial maximises.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Objective {
    /// The sum of the per-class AUCs (the paper's).
    PerClass,
    /// The sum of the per-class AUCs plus the class-agnostic AUC.
    #[default]
    #[value(name = "per-class+agnostic")]
    PerClassAndAgnostic,
}

impl Objective {
    /// The name `drow tune-voting --objective` takes (and the tuning record holds).
    pub fn name(self) -> &'static str {
        match self {
            Objective::PerClass => "per-class",
            Objective::PerClassAndAgnostic => "per-class+agnostic",
        }
    }
}

/// Per-class and agnostic AUCs at one radius and the objective's sum of them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Score {
    /// AUC of wheelchair, walker, person (`None`: no labels, or no detections).
    pub auc: [Option<f64>; 3],
    /// Labels of each class.
    pub labels: [usize; 3],
    /// Class-agnostic AUC (`None`: no labels, or no detections).
    pub agnostic: Option<f64>,
    /// What `total` sums.
    pub objective: Objective,
    /// Sum of the AUCs of the classes that have labels (missing AUC counts 0), plus the
    /// agnostic AUC where the objective includes it.
    pub total: f64,
}

impl Score {
    /// The objective from the first radius of an evaluation.
    pub fn of(report: &EvalReport, objective: Objective) -> Score {
        let mut s = Score { auc: [None; 3], labels: [0; 3], agnostic: None, objective, total: 0.0 };
        if let Some(r) = report.radii.first() {
            for (k, class) in FOREGROUND.iter().enumerate() {
                if let Some(sc) = r.scopes.iter().find(|sc| sc.scope == Scope::Class(*class)) {
                    s.labels[k] = sc.curve.n_labels;
                    s.auc[k] = sc.metrics.auc;
                    if sc.curve.n_labels > 0 {
                        s.total += sc.metrics.auc.unwrap_or(0.0);
                    }
                }
            }
            if let Some(sc) = r.scopes.iter().find(|sc| sc.scope == Scope::Agnostic) {
                s.agnostic = sc.metrics.auc;
                if objective == Objective::PerClassAndAgnostic && sc.curve.n_labels > 0 {
                    s.total += sc.metrics.auc.unwrap_or(0.0);
                }
            }
        }
        s
    }

    /// `wheelchair 61.2 walker 70.3 person 55.0 agnostic 60.1 (sum 246.6)`, in percent;
    /// classes without labels are left out, and the agnostic AUC is in brackets where the
    /// objective does not count it.
    pub fn summary(&self) -> String {
        let mut parts: Vec<String> = FOREGROUND
            .iter()
            .zip(self.auc.iter().zip(self.labels))
            .filter(|(_, (_, n))| *n > 0)
            .map(|(c, (a, _))| format!("{} {:.1}", c.name(), 100.0 * a.unwrap_or(0.0)))
            .collect();
        let agnostic = 100.0 * self.agnostic.unwrap_or(0.0);
        parts.push(match self.objective {
            Objective::PerClassAndAgnostic => format!("agnostic {agnostic:.1}"),
            Objective::PerClass => format!("[agnostic {agnostic:.1}]"),
        });
        parts.push(format!("(sum {:.1})", 100.0 * self.total));
        parts.join(" ")
    }

    /// `{"wheelchair": auc|null, ..., "agnostic": auc|null, "objective": name, "sum": total}`
    /// (classes without labels: null).
    pub fn to_json(&self) -> serde_json::Value {
        let mut m = serde_json::Map::new();
        for (k, class) in FOREGROUND.iter().enumerate() {
            let v = if self.labels[k] > 0 { serde_json::json!(self.auc[k].unwrap_or(0.0)) } else { serde_json::Value::Null };
            m.insert(class.name().to_string(), v);
        }
        m.insert("agnostic".into(), serde_json::json!(self.agnostic));
        m.insert("objective".into(), serde_json::json!(self.objective.name()));
        m.insert("sum".into(), serde_json::json!(self.total));
        serde_json::Value::Object(m)
    }
}

/// Where the search looks; `[min, max]` per parameter.
#[derive(Clone, Debug, PartialEq)]
pub struct SearchSpace {
    /// Gaussian blur sigma, grid cells (log-uniform).
    pub blur_sigma: [f64; 2],
    /// Blur taps, odd values only.
    pub blur_win: [usize; 2],
    /// Grid cell size, metres (log-uniform).
    pub bin_size: [f64; 2],
    /// Vote collection radius, metres.
    pub vote_collect_radius: [f64; 2],
    /// Vote threshold (log-uniform).
    pub min_thresh: [f64; 2],
    /// Each class weight.
    pub class_weight: [f64; 2],
    /// Vote support, votes (0 is the paper's plain mean).
    pub support_votes: [f64; 2],
}

impl Default for SearchSpace {
    /// Ranges around the paper's tuned values (which lie inside all of them).
    fn default() -> Self {
        SearchSpace {
            blur_sigma: [0.5, 6.0],
            blur_win: [3, 21],
            bin_size: [0.02, 0.2],
            vote_collect_radius: [0.1, 1.5],
            min_thresh: [1e-4, 0.2],
            class_weight: [0.05, 1.0],
            support_votes: [0.0, 10.0],
        }
    }
}

fn lin(r: [f64; 2], u: f64) -> f64 {
    r[0] + u * (r[1] - r[0])
}
fn lin_inv(r: [f64; 2], v: f64) -> f64 {
    ((v - r[0]) / (r[1] - r[0])).clamp(0.0, 1.0)
}
fn log(r: [f64; 2], u: f64) -> f64 {
    (r[0].ln() + u * (r[1].ln() - r[0].ln())).exp()
}
fn log_inv(r: [f64; 2], v: f64) -> f64 {
    ((v.max(f64::MIN_POSITIVE).ln() - r[0].ln()) / (r[1].ln() - r[0].ln())).clamp(0.0, 1.0)
}

impl SearchSpace {
    /// Checks the ranges; the message names the one at fault.
    pub fn validate(&self) -> Result<()> {
        let ranges = [
            ("blur_sigma", self.blur_sigma, true),
            ("bin_size", self.bin_size, true),
            ("vote_collect_radius", self.vote_collect_radius, false),
            ("min_thresh", self.min_thresh, true),
            ("class_weight", self.class_weight, false),
            ("support_votes", self.support_votes, false),
        ];
        for (name, r, logscale) in ranges {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] < r[1] && (!logscale || r[0] > 0.0) && r[0] >= 0.0) {
                return Err(Error::Invalid(format!("search range {name} = {r:?} (need 0 <= min < max{})", if logscale { ", min > 0" } else { "" })));
            }
        }
        let [a, b] = self.blur_win;
        if a % 2 == 0 || b % 2 == 0 || a > b {
            return Err(Error::Invalid(format!("search range blur_win = {:?} (need odd min <= odd max)", self.blur_win)));
        }
        Ok(())
    }

    fn win_choices(&self) -> usize {
        (self.blur_win[1] - self.blur_win[0]) / 2 + 1
    }

    /// The parameters at unit-cube point `u`, class weights scaled to a largest of 1 (see the
    /// module doc); fields the search does not touch come from `base`.
    fn params(&self, u: &[f64; DIMS], base: &VotingParams) -> VotingParams {
        let choices = self.win_choices();
        let win_index = ((u[1] * choices as f64) as usize).min(choices - 1);
        let weights = [lin(self.class_weight, u[5]), lin(self.class_weight, u[6]), lin(self.class_weight, u[7])];
        let largest = weights.iter().copied().fold(0.0, f64::max);
        VotingParams {
            blur_sigma: log(self.blur_sigma, u[0]),
            blur_win: self.blur_win[0] + 2 * win_index,
            bin_size: log(self.bin_size, u[2]),
            vote_collect_radius: lin(self.vote_collect_radius, u[3]),
            min_thresh: log(self.min_thresh, u[4]),
            class_weights: if largest > 0.0 { weights.map(|w| w / largest) } else { weights },
            support_votes: lin(self.support_votes, u[8]),
            ..base.clone()
        }
    }

    /// The unit-cube point of `p` (clamped into the space).
    fn unit(&self, p: &VotingParams) -> [f64; DIMS] {
        let choices = self.win_choices();
        let win_index = (p.blur_win.saturating_sub(self.blur_win[0]) / 2).min(choices - 1);
        [
            log_inv(self.blur_sigma, p.blur_sigma),
            (win_index as f64 + 0.5) / choices as f64,
            log_inv(self.bin_size, p.bin_size),
            lin_inv(self.vote_collect_radius, p.vote_collect_radius),
            log_inv(self.min_thresh, p.min_thresh),
            lin_inv(self.class_weight, p.class_weights[0]),
            lin_inv(self.class_weight, p.class_weights[1]),
            lin_inv(self.class_weight, p.class_weights[2]),
            lin_inv(self.support_votes, p.support_votes),
        ]
    }
}

/// How to search.
#[derive(Clone, Debug)]
pub struct SearchOptions {
    /// Parameter sets tried after the starting one.
    pub trials: usize,
    /// Seed of every random draw.
    pub seed: u64,
    /// What a trial maximises.
    pub objective: Objective,
    /// Matching radius of the objective, metres.
    pub radius: f64,
    /// Share of the trials spent on random search (the rest refines), in `[0, 1]`.
    pub random_fraction: f64,
    /// Voting threads per trial.
    pub threads: usize,
    /// The ranges searched.
    pub space: SearchSpace,
}

impl Default for SearchOptions {
    fn default() -> Self {
        SearchOptions { trials: 200, seed: 0, objective: Objective::default(), radius: 0.5, random_fraction: 0.5, threads: 1, space: SearchSpace::default() }
    }
}

/// One scored parameter set.
#[derive(Clone, Debug, PartialEq)]
pub struct Trial {
    /// The parameters.
    pub params: VotingParams,
    /// Their objective.
    pub score: Score,
}

/// What the search found.
#[derive(Clone, Debug)]
pub struct TuneOutcome {
    /// The starting parameters and their score.
    pub start: Trial,
    /// The best parameters (the start itself when nothing beat it).
    pub best: Trial,
    /// Trials run (the start not counted).
    pub trials: usize,
}

/// Searches voting parameters maximising `opts.objective` on `cache` (see the module
/// doc). `progress(n, trial, improved)` is called after each trial.
pub fn tune(
    cache: &FrameCache,
    start: &VotingParams,
    opts: &SearchOptions,
    mut progress: impl FnMut(usize, &Trial, bool),
) -> Result<TuneOutcome> {
    opts.space.validate()?;
    if !(0.0..=1.0).contains(&opts.random_fraction) {
        return Err(Error::Invalid(format!("random_fraction = {} (need a value in [0, 1])", opts.random_fraction)));
    }
    if cache.is_empty() {
        return Err(Error::Invalid("no labelled frames to tune the voting parameters on".into()));
    }
    let space = &opts.space;
    let start = Trial { score: cache.score(start, opts.objective, opts.radius, opts.threads)?, params: start.clone() };
    let mut best = start.clone();
    let mut best_u = space.unit(&best.params);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(opts.seed);
    let random = (opts.trials as f64 * opts.random_fraction).round() as usize;
    let (mut step, mut misses) = (0.15, 0);
    for n in 0..opts.trials {
        let u: [f64; DIMS] = if n < random {
            std::array::from_fn(|_| rng.random::<f64>())
        } else {
            let normal = Normal::new(0.0, step).expect("step is positive");
            std::array::from_fn(|k| (best_u[k] + normal.sample(&mut rng)).clamp(0.0, 1.0))
        };
        let params = space.params(&u, &best.params);
        let trial = Trial { score: cache.score(&params, opts.objective, opts.radius, opts.threads)?, params };
        let improved = trial.score.total > best.score.total;
        if improved {
            best = trial.clone();
            best_u = u;
            misses = 0;
        } else if n >= random {
            misses += 1;
            if misses >= REFINE_PATIENCE {
                step = (step * 0.5).max(0.01);
                misses = 0;
            }
        }
        progress(n + 1, &trial, improved);
    }
    Ok(TuneOutcome { start, best, trials: opts.trials })
}

#[cfg(test)]
mod tests {
    use drow_core::dataset::{FrameLabels, Scan};
    use drow_core::geometry::rphi_to_xy;
    use drow_core::sensor::SensorProfile;
    use std::collections::BTreeMap;
    use super::*;

    /// One sequence of 12 labelled frames, each with a person and a walker; cached network
    /// outputs: 8 beams voting tightly for each object (person-ish / walker-ish), and 16
    /// clutter beams with weak foreground scattered around.
    /// The test frames' windows: 4 samples over 1 m; an object's is a 0.5 m surface.
    const SAMPLES: usize = 4;
    const NARROW: [f32; SAMPLES] = [1.0, 0.0, 0.0, 1.0];

    fn case() -> (Vec<Sequence>, Vec<CachedFrame>) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut labels = BTreeMap::new();
        let mut frames = Vec::new();
        for seq in 0..12u64 {
            let person = (3.0 + 0.2 * seq as f64, 0.3);
            let walker = (5.0, -0.4 + 0.05 * seq as f64);
            labels.insert(seq, FrameLabels { persons: vec![person], walkers: vec![walker], ..Default::default() });
            let (mut probs, mut xy, mut windows) = (Vec::new(), Vec::new(), Vec::new());
            for (obj, p) in [(person, [0.1, 0.02, 0.18, 0.7]), (walker, [0.1, 0.05, 0.65, 0.2])] {
                let (x, y) = rphi_to_xy(obj.0, obj.1);
                for _ in 0..8 {
                    xy.push([x + rng.random_range(-0.08..0.08), y + rng.random_range(-0.08..0.08)]);
                    probs.push(p);
                    windows.extend(NARROW);
                }
            }
            // Clutter: half of it on smooth windows (walls), half on edges.
            for k in 0..16 {
                xy.push([rng.random_range(-6.0..6.0), rng.random_range(0.0..10.0)]);
                let fg: f32 = rng.random_range(0.0..0.5);
                probs.push([1.0 - fg, fg / 3.0, fg / 3.0, fg / 3.0]);
                windows.extend(if k % 2 == 0 { [0.0; SAMPLES] } else { NARROW });
            }
            frames.push(CachedFrame { sequence: 0, seq, probs, xy, windows });
        }
        let scans = (0..12).map(|seq| Scan { seq, time: seq as f64, ranges: vec![1.0; 3] }).collect();
        let mut sensor = SensorProfile::drow_s300();
        sensor.n_beams = 3;
        (vec![Sequence { name: "t".into(), prefix: "t".into(), sensor, scans, labels, odom: None }], frames)
    }

    #[test]
    fn search_is_deterministic_and_never_worse() {
        let (seqs, frames) = case();
        let cache = FrameCache::from_frames(&seqs, frames, SAMPLES, 1.0).unwrap();
        // A poor start: a threshold above every vote leaves no detections at all.
        let start = VotingParams { min_thresh: 5.0, ..Default::default() };
        let opts = SearchOptions { trials: 24, seed: 3, threads: 2, ..Default::default() };
        let mut calls = 0;
        let a = tune(&cache, &start, &opts, |_, _, _| calls += 1).unwrap();
        assert_eq!(calls, 24);
        assert_eq!(a.start.score.total, 0.0);
        assert_eq!(a.start.score.labels, [0, 12, 12]);
        assert!(a.best.score.total > 1.0, "found working parameters: {}", a.best.score.summary());
        assert!(a.best.score.auc[0].is_none(), "no wheelchair labels");
        let b = tune(&cache, &start, &SearchOptions { threads: 1, ..opts.clone() }, |_, _, _| ()).unwrap();
        assert_eq!(a.best, b.best, "same seed, same result, whatever the threads");
        // Starting from the best, nothing is worse than it.
        let again = tune(&cache, &a.best.params, &SearchOptions { seed: 4, ..opts }, |_, _, _| ()).unwrap();
        assert!(again.best.score.total >= a.best.score.total);
        assert_eq!(again.start.score, a.best.score);
        let summary = a.best.score.summary();
        assert!(summary.contains("walker") && summary.contains("person") && !summary.contains("wheelchair"), "{summary}");
    }

    #[test]
    fn searched_class_weights_have_a_largest_of_one() {
        let space = SearchSpace::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for _ in 0..100 {
            let u: [f64; DIMS] = std::array::from_fn(|_| rng.random::<f64>());
            let w = space.params(&u, &VotingParams::default()).class_weights;
            assert!((w.iter().copied().fold(0.0, f64::max) - 1.0).abs() < 1e-12, "{w:?}");
            assert!(w.iter().all(|&x| x >= space.class_weight[0] - 1e-12), "{w:?}");
        }
    }

    #[test]
    fn a_common_weight_factor_changes_no_auc() {
        let (seqs, frames) = case();
        let cache = FrameCache::from_frames(&seqs, frames, SAMPLES, 1.0).unwrap();
        let p = VotingParams { class_weights: [0.3, 0.6, 0.9], min_thresh: 0.03, ..Default::default() };
        let scaled = VotingParams { class_weights: [0.1, 0.2, 0.3], min_thresh: 0.01, ..p.clone() };
        let (a, b) = (cache.score(&p, Objective::default(), 0.5, 1).unwrap(), cache.score(&scaled, Objective::default(), 0.5, 1).unwrap());
        assert!(a.total > 1.0, "{}", a.summary());
        for (x, y) in a.auc.iter().zip(&b.auc).chain([(&a.agnostic, &b.agnostic)]) {
            assert_eq!(x.is_some(), y.is_some());
            assert!((x.unwrap_or(0.0) - y.unwrap_or(0.0)).abs() < 1e-9, "{} vs {}", a.summary(), b.summary());
        }
    }

    #[test]
    fn objective_names_are_the_cli_values() {
        use clap::ValueEnum;
        for o in Objective::value_variants() {
            assert_eq!(Objective::from_str(o.name(), false), Ok(*o));
        }
    }

    #[test]
    fn the_objective_adds_the_agnostic_auc_or_not() {
        let (seqs, frames) = case();
        let cache = FrameCache::from_frames(&seqs, frames, SAMPLES, 1.0).unwrap();
        let p = VotingParams { class_weights: [1.0, 0.05, 1.0], ..Default::default() };
        let paper = cache.score(&p, Objective::PerClass, 0.5, 1).unwrap();
        let both = cache.score(&p, Objective::PerClassAndAgnostic, 0.5, 1).unwrap();
        let agnostic = both.agnostic.expect("labels and detections");
        assert_eq!(paper.auc, both.auc);
        assert!((paper.total - paper.auc[1].unwrap() - paper.auc[2].unwrap()).abs() < 1e-12);
        assert!((both.total - paper.total - agnostic).abs() < 1e-12);
        assert!(paper.summary().contains("[agnostic") && both.summary().contains(" agnostic "), "{} / {}", paper.summary(), both.summary());
        assert_eq!(both.to_json()["objective"], "per-class+agnostic");
        assert_eq!(paper.to_json()["agnostic"], serde_json::json!(agnostic));
    }

    #[test]
    fn shared_names_become_prefixes() {
        let (mut seqs, _) = case();
        seqs.push(seqs[0].clone());
        seqs[1].prefix = "other/t".into();
        let mut third = seqs[0].clone();
        third.name = "u".into();
        seqs.push(third);
        assert_eq!(disambiguate_names(&mut seqs), 2);
        let names: Vec<&str> = seqs.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["t", "other/t", "u"]);
    }

    #[test]
    fn space_round_trips_and_validates() {
        let space = SearchSpace::default();
        // The search's own points have a largest class weight of 1.
        let p = VotingParams { class_weights: [0.4, 1.0, 0.7], support_votes: 2.5, ..Default::default() };
        let q = space.params(&space.unit(&p), &p);
        assert_eq!(q.blur_win, p.blur_win);
        let pairs = [(q.blur_sigma, p.blur_sigma), (q.bin_size, p.bin_size), (q.min_thresh, p.min_thresh), (q.class_weights[1], p.class_weights[1]), (q.support_votes, p.support_votes)];
        for (a, b) in pairs {
            assert!((a - b).abs() < 1e-9 * b.abs().max(1.0), "{a} vs {b}");
        }
        assert!(q.validate().is_ok());
        for u in [[0.0; DIMS], [1.0; DIMS]] {
            assert!(space.params(&u, &p).validate().is_ok(), "corners of the space are valid parameters");
        }
        let bad = SearchSpace { blur_win: [4, 9], ..Default::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("blur_win"));
        let bad = SearchSpace { bin_size: [0.0, 0.1], ..Default::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("bin_size"));
        let (seqs, _) = case();
        let empty = FrameCache::from_frames(&seqs, Vec::new(), SAMPLES, 1.0).unwrap();
        assert!(tune(&empty, &p, &SearchOptions::default(), |_, _, _| ()).unwrap_err().to_string().contains("no labelled frames"));
        let bad = vec![CachedFrame { sequence: 3, seq: 0, probs: vec![], xy: vec![], windows: vec![] }];
        assert!(FrameCache::from_frames(&seqs, bad, SAMPLES, 1.0).is_err());
        let bad = vec![CachedFrame { sequence: 0, seq: 0, probs: vec![[1.0, 0.0, 0.0, 0.0]], xy: vec![[0.0, 1.0]], windows: vec![0.0] }];
        assert!(FrameCache::from_frames(&seqs, bad, SAMPLES, 1.0).err().expect("refused").to_string().contains("window values"));
    }

    #[test]
    fn a_gated_cache_keeps_the_edges_and_drops_the_smooth_windows() {
        let (seqs, frames) = case();
        let cache = FrameCache::from_frames(&seqs, frames.clone(), SAMPLES, 1.0).unwrap();
        let (open, share) = cache.gated(&BeamGate { min_step_m: 0.5, max_width_m: 1.5, stride: 1 });
        assert_eq!(share, 1.0);
        let p = VotingParams::default();
        assert_eq!(open.detections(&p, 1).unwrap(), cache.detections(&p, 1).unwrap(), "wider than the window: every beam passes");
        let (gated, share) = cache.gated(&BeamGate { min_step_m: 0.5, max_width_m: 0.8, stride: 1 });
        assert!((share - 24.0 / 32.0).abs() < 1e-12, "{share}");
        for (g, f) in gated.frames.iter().zip(&frames) {
            for ((gp, fp), window) in g.probs.iter().zip(&f.probs).zip(f.windows.chunks_exact(SAMPLES)) {
                assert_eq!(*gp, if window == NARROW { *fp } else { GATED_PROBS });
            }
        }
        assert!(cache.voting_share(&p) <= 1.0 && gated.voting_share(&p) <= cache.voting_share(&p));
        // The objects sit on edges, so their detections survive the gate.
        let s = Score::of(&gated.report(&p, &[0.5], 1).unwrap(), Objective::default());
        let s0 = Score::of(&cache.report(&p, &[0.5], 1).unwrap(), Objective::default());
        assert!(s.total >= s0.total - 1e-9, "{} vs {}", s.summary(), s0.summary());
    }

    #[test]
    fn a_screened_cache_takes_the_screens_outputs_where_it_sees_no_foreground() {
        let (seqs, frames) = case();
        let cache = FrameCache::from_frames(&seqs, frames.clone(), SAMPLES, 1.0).unwrap();
        // The screen: the objects' beams as they are, the clutter certain background.
        let mut screen_frames = frames.clone();
        for f in &mut screen_frames {
            for (p, xy) in f.probs.iter_mut().zip(&mut f.xy).skip(16) {
                *p = GATED_PROBS;
                *xy = [0.0, 0.0];
            }
        }
        let screen = FrameCache::from_frames(&seqs, screen_frames, SAMPLES, 1.0).unwrap();
        let spec = |min_foreground| ScreenSpec { model: "s.onnx".into(), min_foreground };
        let (all, share) = cache.screened(&screen, &spec(0.0)).unwrap();
        assert_eq!(share, 1.0);
        let p = VotingParams::default();
        assert_eq!(all.detections(&p, 1).unwrap(), cache.detections(&p, 1).unwrap(), "threshold 0: every beam goes on");
        let (screened, share) = cache.screened(&screen, &spec(0.5)).unwrap();
        assert!((share - 16.0 / 32.0).abs() < 1e-12, "{share}");
        for (g, f) in screened.frames.iter().zip(&frames) {
            assert_eq!(&g.probs[..16], &f.probs[..16], "the objects' beams keep the model's outputs");
            assert!(g.probs[16..].iter().all(|p| *p == GATED_PROBS) && g.xy[16..].iter().all(|xy| *xy == [0.0, 0.0]), "the clutter gets the screen's");
        }
        let s = Score::of(&screened.report(&p, &[0.5], 1).unwrap(), Objective::default());
        let s0 = Score::of(&cache.report(&p, &[0.5], 1).unwrap(), Objective::default());
        assert!(s.total >= s0.total - 1e-9, "{} vs {}", s.summary(), s0.summary());
        let short = FrameCache::from_frames(&seqs, frames[..3].to_vec(), SAMPLES, 1.0).unwrap();
        assert!(cache.screened(&short, &spec(0.5)).err().expect("refused").to_string().contains("same frames"));
    }
}
