//! Vote aggregation — the paper's section "Voting": every beam votes, with its foreground
//! probability, for the object centre its offset points at; votes are accumulated in a grid,
//! the grid is blurred, its local maxima are the candidate detections, each vote joins its
//! nearest maximum, and a detection is the mean position and mean class distribution of its
//! votes.
//!
//! Exactly the reference procedure (see `../shared/golden/README.md`, "Joint voting"):
//! - probabilities of wheelchair, walker and person are scaled by `class_weights`; a vote
//!   whose weighted foreground sum is `<= min_thresh` is dropped;
//! - the grid spans `x_range` x `y_range` (default x in [-15, 15), y in [-5, 15)) with
//!   `int(extent / bin_size)` cells per axis; a vote's cell is
//!   `trunc((x - x_min) / bin_size), trunc((y - y_min) / bin_size)` (toward zero), and a vote
//!   whose cell is outside the grid is dropped (from the grid and from the detections);
//! - each vote adds its weighted foreground sum to its cell (float32, as the reference);
//! - the grid is blurred as OpenCV's `GaussianBlur(blur_win, blur_sigma)` with reflect-101
//!   borders ([`blur`]);
//! - maxima are cells `> 0` equal to the maximum of their 3x3 neighbourhood (cells beyond
//!   the border do not count), located at the cell centre, ordered by grid index, x major;
//! - each vote goes to its nearest maximum (the first, on a tie) and is kept when strictly
//!   within `vote_collect_radius`; a maximum that keeps no vote yields no detection;
//! - a detection's x, y and probabilities are plain means over its votes; the
//!   probabilities are the class-weighted vectors as they are (background unscaled, not
//!   renormalised).
//!
//! Only cells near a vote can be non-zero after the blur, so the [`Voter`] blurs and
//! searches only those (bit-identical to blurring the whole grid), in buffers it keeps
//! between scans.
//!
//! Vote support ([`VotingParams::support_votes`] `k`, not in the paper, 0 by default): a
//! detection of `n` votes keeps `n / (n + k)` of its foreground probabilities and the rest
//! goes to its background. The plain mean scores a maximum that one or two beams voted for
//! (a thin post, a stray return) as highly as one a whole pair of legs agrees on.
//! `drow tune-voting` searches `k` with the rest (docs/sim-to-real.md has what it does on
//! real scans).
//!
//! Split voting ([`VotingMode::Split`], the paper's alternative) runs the same steps on one
//! grid per foreground class (a vote adds its weighted class probability), keeps the
//! maxima of every class as candidates, and then suppresses near-duplicates across classes
//! ([`suppress_duplicates`]).

pub mod blur;
mod global;
mod params;
pub mod static_scene;

pub use global::window_votes_to_xy;
pub use params::{VotingMode, VotingParams, DEFAULT_TOML, MAX_BLUR_WIN, MAX_GRID_CELLS};
pub use static_scene::{StaticScene, StaticSceneParams};

use blur::{blur_columns, blur_rows, GaussianKernel, Shape, Span};
use crate::dataset::Class;
use crate::detections::Detection;
use crate::error::{Error, Result};

/// One detection made from votes: DROW-frame position, mean class-weighted distribution
/// `[background, wheelchair, walker, person]`, and how many votes formed it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VoteDetection {
    /// DROW x (right), metres.
    pub x: f64,
    /// DROW y (forward), metres.
    pub y: f64,
    /// Mean class-weighted probabilities of the votes.
    pub probs: [f64; 4],
    /// Votes that formed the detection.
    pub votes: u32,
}

impl VoteDetection {
    /// As a JSON-lines [`Detection`] of frame `seq` of `sequence`.
    pub fn to_detection(&self, sequence: &str, seq: u64) -> Detection {
        Detection { sequence: sequence.to_string(), seq, x: self.x, y: self.y, probs: self.probs, votes: Some(self.votes) }
    }
}

/// A split-voting candidate: a detection of one class's grid, scored by that class's
/// mean probability.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SplitCandidate {
    /// The detection (its `probs` are the full mean distribution of its votes).
    pub detection: VoteDetection,
    /// The grid it came from.
    pub class: Class,
    /// `detection.probs[class]`.
    pub score: f64,
}

/// Split voting's cross-class suppression, greedy: candidates are visited by descending
/// score (ties: earlier candidate first); a candidate not yet suppressed is kept and
/// suppresses every later-visited one (of any class, its own included) whose position is
/// within `radius` metres (`<=`). Returns, per candidate, whether it is kept.
pub fn suppress_duplicates(candidates: &[SplitCandidate], radius: f64, order: &mut Vec<usize>, keep: &mut Vec<bool>) {
    order.clear();
    order.extend(0..candidates.len());
    order.sort_by(|&a, &b| candidates[b].score.total_cmp(&candidates[a].score).then(a.cmp(&b)));
    keep.clear();
    keep.resize(candidates.len(), true);
    for (n, &i) in order.iter().enumerate() {
        if !keep[i] {
            continue;
        }
        let a = &candidates[i].detection;
        for &j in &order[n + 1..] {
            let b = &candidates[j].detection;
            if keep[j] && ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt() <= radius {
                keep[j] = false;
            }
        }
    }
}

/// A vote that passed the threshold and landed in the grid.
#[derive(Clone, Copy, Debug)]
struct Vote {
    x: f64,
    y: f64,
    cell: u32,
    /// Class-weighted probabilities (float32, as the reference).
    probs: [f32; 4],
    /// Weighted foreground sum.
    foreground: f32,
}

/// Running sums of the votes of one maximum.
#[derive(Clone, Copy, Debug, Default)]
struct Sums {
    x: f64,
    y: f64,
    probs: [f64; 4],
    votes: u32,
}

/// Reusable vote aggregator: holds the grid buffers, so that scans after the first
/// allocate nothing but their output.
pub struct Voter {
    params: VotingParams,
    shape: Shape,
    kernel: GaussianKernel,
    votes: Vec<Vote>,
    cells: Vec<u32>,
    grid: Vec<f32>,
    rows_blurred: Vec<f32>,
    blurred: Vec<f32>,
    row_spans: Vec<Span>,
    spans: Vec<Span>,
    gathered: Vec<Span>,
    scratch: Vec<f32>,
    maxima: Vec<[f64; 2]>,
    sums: Vec<Sums>,
    candidates: Vec<SplitCandidate>,
    order: Vec<usize>,
    keep: Vec<bool>,
}

impl Voter {
    /// A voter for these parameters (validated here).
    pub fn new(params: VotingParams) -> Result<Self> {
        params.validate().map_err(|m| Error::Invalid(format!("voting parameters: {m}")))?;
        let (nx, ny) = params.grid_shape();
        let cells = nx * ny;
        Ok(Voter {
            kernel: GaussianKernel::new(params.blur_win, params.blur_sigma)?,
            shape: Shape { nx, ny },
            params,
            votes: Vec::new(),
            cells: Vec::new(),
            grid: vec![0.0; cells],
            rows_blurred: vec![0.0; cells],
            blurred: vec![0.0; cells],
            row_spans: Vec::new(),
            spans: Vec::new(),
            gathered: Vec::new(),
            scratch: Vec::new(),
            maxima: Vec::new(),
            sums: Vec::new(),
            candidates: Vec::new(),
            order: Vec::new(),
            keep: Vec::new(),
        })
    }

    /// The parameters in use.
    pub fn params(&self) -> &VotingParams {
        &self.params
    }

    /// Grid size `(nx, ny)` in cells.
    pub fn grid_shape(&self) -> (usize, usize) {
        (self.shape.nx, self.shape.ny)
    }

    /// Detections of one scan from its per-beam softmax outputs `probs`
    /// (`[bg, wheelchair, walker, person]`) and global DROW x/y vote positions `xy`
    /// (see [`window_votes_to_xy`]).
    pub fn vote(&mut self, probs: &[[f32; 4]], xy: &[[f64; 2]]) -> Result<Vec<VoteDetection>> {
        let mut out = Vec::new();
        self.vote_into(probs, xy, &mut out)?;
        Ok(out)
    }

    /// As [`Voter::vote`], writing into `out` (cleared first) so that a caller that keeps
    /// `out` allocates nothing per scan.
    pub fn vote_into(&mut self, probs: &[[f32; 4]], xy: &[[f64; 2]], out: &mut Vec<VoteDetection>) -> Result<()> {
        out.clear();
        self.collect_votes(probs, xy)?;
        if self.votes.is_empty() {
            return Ok(());
        }
        self.plan_spans();
        match self.params.mode {
            VotingMode::Joint => self.detect(|v| v.foreground, out),
            VotingMode::Split => {
                self.candidates.clear();
                for class in Class::FOREGROUND {
                    let c = class.index();
                    let first = out.len();
                    self.detect(|v| v.probs[c], out);
                    self.candidates.extend(
                        out.drain(first..).map(|detection| SplitCandidate { detection, class, score: detection.probs[c] }),
                    );
                }
                suppress_duplicates(&self.candidates, self.params.split_nms_radius, &mut self.order, &mut self.keep);
                out.extend(self.candidates.iter().zip(&self.keep).filter(|(_, k)| **k).map(|(c, _)| c.detection));
            }
        }
        Ok(())
    }

    /// Weighs, thresholds and bins the votes of a scan into `self.votes`.
    fn collect_votes(&mut self, probs: &[[f32; 4]], xy: &[[f64; 2]]) -> Result<()> {
        if probs.len() != xy.len() {
            return Err(Error::Invalid(format!("voting: {} probability vectors but {} vote positions", probs.len(), xy.len())));
        }
        let p = &self.params;
        let w = p.class_weights;
        let (x_min, y_min) = (p.x_range[0], p.y_range[0]);
        self.votes.clear();
        for (i, (pr, &[x, y])) in probs.iter().zip(xy).enumerate() {
            if !pr.iter().all(|v| v.is_finite() && *v >= 0.0) {
                return Err(Error::Invalid(format!("voting: beam {i} has probabilities {pr:?} (need finite values >= 0)")));
            }
            if !(x.is_finite() && y.is_finite()) {
                return Err(Error::Invalid(format!("voting: beam {i} votes for a non-finite position ({x}, {y})")));
            }
            let weighted = [pr[0], (pr[1] as f64 * w[0]) as f32, (pr[2] as f64 * w[1]) as f32, (pr[3] as f64 * w[2]) as f32];
            let foreground = weighted[1] + weighted[2] + weighted[3];
            if foreground as f64 <= p.min_thresh {
                continue;
            }
            // Truncation toward zero, as the reference: a vote up to one cell below the
            // minimum still lands in the first cell.
            let (ix, iy) = (((x - x_min) / p.bin_size) as i64, ((y - y_min) / p.bin_size) as i64);
            if ix < 0 || iy < 0 || ix >= self.shape.nx as i64 || iy >= self.shape.ny as i64 {
                continue;
            }
            let cell = (ix as usize * self.shape.ny + iy as usize) as u32;
            self.votes.push(Vote { x, y, cell, probs: weighted, foreground });
        }
        Ok(())
    }

    /// The cells the blur must evaluate: along y within the kernel radius of a voted cell
    /// (`row_spans`), then along x within the radius of those (`spans`), sorted, x major.
    fn plan_spans(&mut self) {
        let r = self.kernel.radius() as u32;
        let (nx, ny) = (self.shape.nx as u32, self.shape.ny as u32);
        self.cells.clear();
        self.cells.extend(self.votes.iter().map(|v| v.cell));
        self.cells.sort_unstable();
        self.cells.dedup();
        self.row_spans.clear();
        for &cell in &self.cells {
            let (row, y) = (cell / ny, cell % ny);
            let span = Span { row, start: y.saturating_sub(r), end: (y + r + 1).min(ny) };
            push_merged(&mut self.row_spans, span);
        }
        self.spans.clear();
        let mut first = 0;
        let mut next_row = 0;
        let mut i = 0;
        while i < self.row_spans.len() {
            let source = self.row_spans[i].row;
            for row in source.saturating_sub(r).max(next_row)..(source + r + 1).min(nx) {
                while self.row_spans[first].row + r < row {
                    first += 1;
                }
                self.gathered.clear();
                self.gathered.extend(self.row_spans[first..].iter().take_while(|s| s.row <= row + r).map(|s| Span { row, ..*s }));
                self.gathered.sort_unstable();
                for &s in &self.gathered {
                    push_merged(&mut self.spans, s);
                }
            }
            next_row = next_row.max((source + r + 1).min(nx));
            while i < self.row_spans.len() && self.row_spans[i].row == source {
                i += 1;
            }
        }
    }

    /// One grid pass: accumulate `weight` of every vote, blur, find maxima, collect votes,
    /// append the detections to `out`, and leave the buffers zeroed.
    fn detect(&mut self, weight: impl Fn(&Vote) -> f32, out: &mut Vec<VoteDetection>) {
        for v in &self.votes {
            self.grid[v.cell as usize] += weight(v);
        }
        blur_rows(&self.grid, &mut self.rows_blurred, self.shape, &self.row_spans, &self.kernel, &mut self.scratch);
        blur_columns(&self.rows_blurred, &mut self.blurred, self.shape, &self.spans, &self.kernel);
        self.find_maxima();
        self.collect(out);
        for v in &self.votes {
            self.grid[v.cell as usize] = 0.0;
        }
        for (buf, spans) in [(&mut self.rows_blurred, &self.row_spans), (&mut self.blurred, &self.spans)] {
            for s in spans.iter() {
                let at = s.row as usize * self.shape.ny;
                buf[at + s.start as usize..at + s.end as usize].fill(0.0);
            }
        }
    }

    /// Cells `> 0` that equal their 3x3 maximum, as cell-centre positions, x major.
    fn find_maxima(&mut self) {
        let Shape { nx, ny } = self.shape;
        let (x_min, y_min, bin) = (self.params.x_range[0], self.params.y_range[0], self.params.bin_size);
        let g = &self.blurred;
        self.maxima.clear();
        for s in &self.spans {
            let x = s.row as usize;
            let (x0, x1) = (x.saturating_sub(1), (x + 1).min(nx - 1));
            for y in s.start as usize..s.end as usize {
                let v = g[x * ny + y];
                if v <= 0.0 {
                    continue;
                }
                let (y0, y1) = (y.saturating_sub(1), (y + 1).min(ny - 1));
                let is_max = (x0..=x1).all(|xn| g[xn * ny + y0..=xn * ny + y1].iter().all(|&n| n <= v));
                if is_max {
                    self.maxima.push([x as f64 * bin + x_min + bin / 2.0, y as f64 * bin + y_min + bin / 2.0]);
                }
            }
        }
    }

    /// Every vote joins its nearest maximum if strictly within the collect radius;
    /// appends the mean of each maximum's votes to `out`.
    fn collect(&mut self, out: &mut Vec<VoteDetection>) {
        let radius = self.params.vote_collect_radius;
        let r2 = radius * radius;
        self.sums.clear();
        self.sums.resize(self.maxima.len(), Sums::default());
        for v in &self.votes {
            // Maxima are sorted by x, and only one closer than the radius can keep the vote.
            let first = self.maxima.partition_point(|m| m[0] <= v.x - radius);
            let mut best: Option<(f64, usize)> = None;
            for (k, m) in self.maxima[first..].iter().enumerate().take_while(|(_, m)| m[0] < v.x + radius) {
                let d2 = (v.x - m[0]).powi(2) + (v.y - m[1]).powi(2);
                if best.is_none_or(|(b, _)| d2 < b) {
                    best = Some((d2, first + k));
                }
            }
            if let Some((_, k)) = best.filter(|(d2, _)| *d2 < r2) {
                let s = &mut self.sums[k];
                s.x += v.x;
                s.y += v.y;
                for (acc, &p) in s.probs.iter_mut().zip(&v.probs) {
                    *acc += p as f64;
                }
                s.votes += 1;
            }
        }
        let support = self.params.support_votes;
        out.extend(self.sums.iter().filter(|s| s.votes > 0).map(|s| {
            let n = s.votes as f64;
            let mut probs = s.probs.map(|p| p / n);
            if support > 0.0 {
                move_to_background(&mut probs, support / (n + support));
            }
            VoteDetection { x: s.x / n, y: s.y / n, probs, votes: s.votes }
        }));
    }
}

/// Moves `share` of each foreground probability of `probs` to its background, so the sum
/// stays (the vote support here, and the static-scene suppression).
pub(crate) fn move_to_background(probs: &mut [f64; 4], share: f64) {
    let taken: f64 = probs[1..].iter().map(|p| p * share).sum();
    probs[0] += taken;
    probs[1..].iter_mut().for_each(|p| *p *= 1.0 - share);
}

/// Appends `span` to row-sorted `spans`, merging it into the last one when they touch.
fn push_merged(spans: &mut Vec<Span>, span: Span) {
    match spans.last_mut() {
        Some(last) if last.row == span.row && span.start <= last.end => last.end = last.end.max(span.end),
        _ => spans.push(span),
    }
}

#[cfg(test)]
mod tests;
