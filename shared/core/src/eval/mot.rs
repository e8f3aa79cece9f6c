//! Tracking metrics over frames with ground-truth identities, each a port of TrackEval
//! (Luiten et al., the HOTA authors' evaluation code, `trackeval` 1.3.0: `metrics/clear.py`,
//! `identity.py`, `hota.py`), which is the reference: `tests/cli/mot.rs` checks every number
//! against it on the same frames (`drow eval --tracks --export-frames`).
//!
//! **Similarity.** TrackEval scores pairs by a similarity in [0, 1]. For points it has its own
//! Euclidean one (`_BaseDataset._calculate_euclidean_similarity`, MOT15-3D's):
//! `s = max(0, 1 - d / zero_distance)`. We use it with `zero_distance = 2 r`, `r` the matching
//! radius (0.5 m): `s = max(0, 1 - d / (2 r))`, so TrackEval's default CLEAR/Identity threshold
//! `s >= 0.5` is exactly `d <= r` (MOT15-3D's 2 m and 1 m are the same convention), and HOTA's
//! thresholds `alpha = 0.05, 0.10, ..., 0.95` span `d <= 1.9 r` down to `d <= 0.1 r`.
//!
//! - CLEAR-MOT (Bernardin and Stiefelhagen, 2008), TrackEval's matching: per frame, the
//!   assignment that maximises the summed score, a pair's score being its similarity plus 1000
//!   if the truth was matched to that track in the previous frame, pairs below the threshold
//!   never made. A truth matched to another track than the last one it had (any number of frames
//!   back) is an identity switch. MOTA = 1 - (misses + false positives + switches) / truths; MOTP
//!   is TrackEval's (the mean similarity of the matches) and `motp_m` the mean distance, metres.
//! - IDF1 (Ristani et al., 2016): truth and track identities paired once over the sequence by the
//!   assignment that maximises the frames they coincide (similarity >= 0.5) (IDTP);
//!   IDF1 = 2 IDTP / (2 IDTP + IDFP + IDFN).
//! - HOTA (Luiten et al., 2020): per alpha, each frame's truths and tracks paired by the
//!   assignment that maximises similarity times the pair's global alignment (their
//!   similarity-weighted Jaccard over the sequence), pairs of similarity >= alpha counting as
//!   true positives (TP); DetA = TP / (TP + FN + FP), AssA = the mean over the TPs of their
//!   identities' TPA / (TPA + FNA + FPA), HOTA = sqrt(DetA AssA), LocA = mean similarity of the
//!   TPs; DetRe, DetPr, AssRe, AssPr likewise. Each is reported as the mean over the 19 alphas,
//!   as TrackEval does; the per-alpha HOTA, DetA, AssA and LocA come along (`*_alpha`).
//!
//! Several sequences combine as TrackEval's `combine_sequences`: each is matched on its own
//! (identities never pair across sequences), counts add up, AssA, AssRe, AssPr and LocA are
//! averaged weighted by TP.
//!
//! Differences from TrackEval, only where it gives a number to an empty denominator: MOTA is
//! undefined (NaN, JSON `null`) without truths (TrackEval: -FP), MOTP without matches, IDF1
//! without truths and tracks, HOTA and its parts without truths and tracks. Like TrackEval, an
//! alpha without TPs has LocA 1 and AssA 0, and a frame without truths or without tracks leaves
//! the "previous frame" of CLEAR's continuity bonus as it was.
//!
//! Changed from our first version (which TrackEval now defines): CLEAR's continuity was "a truth
//! keeps its last track, matched any number of frames back, while within the radius, the rest
//! by the cheapest assignment that pairs the most"; TrackEval's bonus holds only for last
//! frame's matches and the assignment maximises the summed similarity (which can pair fewer).
//! Distances are `sqrt(dx² + dy²)` as numpy computes them, so both sides see the same bits.
//!
//! The assignments are `pathfinding`'s Kuhn-Munkres (TrackEval: scipy's
//! `linear_sum_assignment`), on scores in integer units of 1e-9.

use crate::dataset::{Class, FrameIds, Sequence};
use crate::geometry::rphi_to_xy;
use crate::track::{TrackRecord, TrackState};
use pathfinding::prelude::{kuhn_munkres, Matrix};
use std::collections::{BTreeMap, HashMap};

/// One frame: the true objects and the tracks, each with its identity and its position (any
/// common metric frame).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MotFrame {
    pub truth: Vec<(u64, [f64; 2])>,
    pub tracks: Vec<(u64, [f64; 2])>,
}

/// HOTA's localisation thresholds: TrackEval's `np.arange(0.05, 0.99, 0.05)`.
pub const ALPHAS: usize = 19;

/// The `a`-th of HOTA's thresholds, as numpy computes it.
pub fn alpha(a: usize) -> f64 {
    0.05 + a as f64 * 0.05
}

/// CLEAR's and Identity's similarity threshold (TrackEval's default): `d <= r`.
pub const THRESHOLD: f64 = 0.5;

/// TrackEval's `np.finfo('float').eps`, its tolerance on thresholds.
const EPS: f64 = f64::EPSILON;

/// Scores enter the Kuhn-Munkres solver in units of 1e-9 (it needs an ordered integer weight).
const SCALE: f64 = 1e9;

/// The bonus TrackEval adds to last frame's pairs in CLEAR's matching.
const CONTINUITY_BONUS: f64 = 1000.0;

/// The metrics of a set of frames. Fractions; NaN where undefined ([the module](self)).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct MotMetrics {
    pub frames: usize,
    pub truths: usize,
    /// Track positions scored.
    pub tracks: usize,
    pub matches: usize,
    pub misses: usize,
    pub false_positives: usize,
    pub id_switches: usize,
    pub mota: f64,
    /// TrackEval's MOTP: the mean similarity of the matches.
    pub motp: f64,
    /// The mean distance of the matches, metres.
    pub motp_m: f64,
    pub idtp: usize,
    pub idfp: usize,
    pub idfn: usize,
    pub idf1: f64,
    /// HOTA and its parts, each the mean over the [`ALPHAS`].
    pub hota: f64,
    pub deta: f64,
    pub assa: f64,
    pub loca: f64,
    pub detre: f64,
    pub detpr: f64,
    pub assre: f64,
    pub asspr: f64,
    /// HOTA, DetA, AssA, LocA at each alpha ([`alpha`]).
    pub hota_alpha: [f64; ALPHAS],
    pub deta_alpha: [f64; ALPHAS],
    pub assa_alpha: [f64; ALPHAS],
    pub loca_alpha: [f64; ALPHAS],
}

/// What one sequence contributes; sequences add up (TrackEval's `combine_sequences`).
#[derive(Clone, Debug, Default)]
struct Tally {
    frames: usize,
    truths: usize,
    tracks: usize,
    matches: usize,
    id_switches: usize,
    distance_sum: f64,
    similarity_sum: f64,
    idtp: usize,
    /// Per alpha: HOTA's TP, FN, FP; the TP-weighted sums of AssA, AssRe, AssPr; the summed
    /// similarity of the TPs.
    tp: [usize; ALPHAS],
    fn_: [usize; ALPHAS],
    fp: [usize; ALPHAS],
    ass_a: [f64; ALPHAS],
    ass_re: [f64; ALPHAS],
    ass_pr: [f64; ALPHAS],
    loc: [f64; ALPHAS],
}

impl Tally {
    fn add(&mut self, o: &Tally) {
        self.frames += o.frames;
        self.truths += o.truths;
        self.tracks += o.tracks;
        self.matches += o.matches;
        self.id_switches += o.id_switches;
        self.distance_sum += o.distance_sum;
        self.similarity_sum += o.similarity_sum;
        self.idtp += o.idtp;
        for a in 0..ALPHAS {
            self.tp[a] += o.tp[a];
            self.fn_[a] += o.fn_[a];
            self.fp[a] += o.fp[a];
            self.ass_a[a] += o.ass_a[a];
            self.ass_re[a] += o.ass_re[a];
            self.ass_pr[a] += o.ass_pr[a];
            self.loc[a] += o.loc[a];
        }
    }

    fn metrics(&self) -> MotMetrics {
        let ratio = |n: f64, d: usize| if d == 0 { f64::NAN } else { n / d as f64 };
        let guarded = |n: f64, d: usize| n / d.max(1) as f64;
        let mean = |v: &[f64; ALPHAS]| v.iter().sum::<f64>() / ALPHAS as f64;
        let mut m = MotMetrics {
            frames: self.frames,
            truths: self.truths,
            tracks: self.tracks,
            matches: self.matches,
            misses: self.truths - self.matches,
            false_positives: self.tracks - self.matches,
            id_switches: self.id_switches,
            motp: ratio(self.similarity_sum, self.matches),
            motp_m: ratio(self.distance_sum, self.matches),
            idtp: self.idtp,
            idfp: self.tracks - self.idtp,
            idfn: self.truths - self.idtp,
            ..Default::default()
        };
        m.mota = 1.0 - ratio((m.misses + m.false_positives + m.id_switches) as f64, m.truths);
        m.idf1 = ratio(2.0 * m.idtp as f64, 2 * m.idtp + m.idfp + m.idfn);
        let (mut detre, mut detpr, mut assre, mut asspr) = ([0.0; ALPHAS], [0.0; ALPHAS], [0.0; ALPHAS], [0.0; ALPHAS]);
        for a in 0..ALPHAS {
            let (tp, fn_, fp) = (self.tp[a], self.fn_[a], self.fp[a]);
            detre[a] = guarded(tp as f64, tp + fn_);
            detpr[a] = guarded(tp as f64, tp + fp);
            m.deta_alpha[a] = guarded(tp as f64, tp + fn_ + fp);
            m.assa_alpha[a] = guarded(self.ass_a[a], tp);
            assre[a] = guarded(self.ass_re[a], tp);
            asspr[a] = guarded(self.ass_pr[a], tp);
            m.loca_alpha[a] = if tp == 0 { 1.0 } else { self.loc[a] / tp as f64 };
            m.hota_alpha[a] = (m.deta_alpha[a] * m.assa_alpha[a]).sqrt();
        }
        if self.truths == 0 && self.tracks == 0 {
            for v in [&mut m.hota_alpha, &mut m.deta_alpha, &mut m.assa_alpha, &mut m.loca_alpha] {
                *v = [f64::NAN; ALPHAS];
            }
            for v in [&mut detre, &mut detpr, &mut assre, &mut asspr] {
                *v = [f64::NAN; ALPHAS];
            }
        }
        (m.hota, m.deta, m.assa, m.loca) = (mean(&m.hota_alpha), mean(&m.deta_alpha), mean(&m.assa_alpha), mean(&m.loca_alpha));
        (m.detre, m.detpr, m.assre, m.asspr) = (mean(&detre), mean(&detpr), mean(&assre), mean(&asspr));
        m
    }
}

/// Euclidean distance as numpy's `linalg.norm` computes it (no `hypot`), bit for bit.
fn distance(a: &[f64; 2], b: &[f64; 2]) -> f64 {
    let (dx, dy) = (a[0] - b[0], a[1] - b[1]);
    (dx * dx + dy * dy).sqrt()
}

/// The similarity of two positions at matching radius `radius`: `max(0, 1 - d / (2 r))`
/// (TrackEval's Euclidean similarity with `zero_distance = 2 r`).
pub fn similarity(a: &[f64; 2], b: &[f64; 2], radius: f64) -> f64 {
    (1.0 - distance(a, b) / (2.0 * radius)).max(0.0)
}

/// The one-to-one pairing of `rows` and `columns` that maximises the summed `score` (>= 0):
/// TrackEval's `linear_sum_assignment(-score)`. Every row of the smaller side is paired (some
/// at score 0), each pair with its score; the caller keeps those it counts.
fn max_score_pairs(rows: usize, columns: usize, score: impl Fn(usize, usize) -> f64) -> Vec<(usize, usize, f64)> {
    if rows == 0 || columns == 0 {
        return Vec::new();
    }
    // Square, the padding at 0: the solver needs no more rows than columns.
    let n = rows.max(columns);
    let mut weights = Matrix::new(n, n, 0i64);
    let mut scores = vec![0.0; rows * columns];
    for i in 0..rows {
        for j in 0..columns {
            scores[i * columns + j] = score(i, j);
            weights[(i, j)] = (scores[i * columns + j] * SCALE).round() as i64;
        }
    }
    let (_, assigned) = kuhn_munkres(&weights);
    (0..rows).filter(|&i| assigned[i] < columns).map(|i| (i, assigned[i], scores[i * columns + assigned[i]])).collect()
}

/// CLEAR-MOT, IDF1 and HOTA of the `frames` (in time order) of one sequence at `radius` metres.
pub fn mot_metrics(frames: &[MotFrame], radius: f64) -> MotMetrics {
    tally(frames, radius).metrics()
}

/// The same over several sequences, each matched on its own and combined as TrackEval does.
pub fn mot_metrics_of_sequences<F: AsRef<[MotFrame]>>(sequences: &[F], radius: f64) -> MotMetrics {
    let mut total = Tally::default();
    for frames in sequences {
        total.add(&tally(frames.as_ref(), radius));
    }
    total.metrics()
}

fn tally(frames: &[MotFrame], radius: f64) -> Tally {
    // Each frame's similarities, truths by rows.
    let similarities: Vec<Vec<f64>> = frames
        .iter()
        .map(|f| f.truth.iter().flat_map(|(_, g)| f.tracks.iter().map(move |(_, h)| similarity(g, h, radius))).collect())
        .collect();
    let mut t = Tally { frames: frames.len(), ..Default::default() };
    for f in frames {
        t.truths += f.truth.len();
        t.tracks += f.tracks.len();
    }
    clear(frames, &similarities, &mut t);
    t.idtp = identity_tp(frames, &similarities);
    hota(frames, &similarities, &mut t);
    t
}

/// CLEAR-MOT's matches, switches and summed distances and similarities (TrackEval's `CLEAR`).
fn clear(frames: &[MotFrame], similarities: &[Vec<f64>], t: &mut Tally) {
    // The last track each truth was matched to (switches), and last frame's matches (bonus).
    let mut last_track: HashMap<u64, u64> = HashMap::new();
    let mut previous_frame: HashMap<u64, u64> = HashMap::new();
    for (frame, sim) in frames.iter().zip(similarities) {
        let (truth, tracks) = (&frame.truth, &frame.tracks);
        if truth.is_empty() || tracks.is_empty() {
            continue; // TrackEval leaves `prev_timestep_tracker_id` as it was.
        }
        let pairs = max_score_pairs(truth.len(), tracks.len(), |i, j| {
            let s = sim[i * tracks.len() + j];
            if s < THRESHOLD - EPS {
                0.0
            } else if previous_frame.get(&truth[i].0) == Some(&tracks[j].0) {
                CONTINUITY_BONUS + s
            } else {
                s
            }
        });
        previous_frame.clear();
        for (i, j, _) in pairs.into_iter().filter(|p| p.2 > EPS) {
            let (g, h) = (truth[i].0, tracks[j].0);
            if last_track.insert(g, h).is_some_and(|before| before != h) {
                t.id_switches += 1;
            }
            previous_frame.insert(g, h);
            t.matches += 1;
            t.similarity_sum += sim[i * tracks.len() + j];
            t.distance_sum += distance(&truth[i].1, &tracks[j].1);
        }
    }
}

/// Truth and track identities to indices 0.., in order of first appearance.
fn id_indices(frames: &[MotFrame]) -> (HashMap<u64, usize>, HashMap<u64, usize>) {
    let (mut truth, mut tracks) = (HashMap::new(), HashMap::new());
    for f in frames {
        for (g, _) in &f.truth {
            let next = truth.len();
            truth.entry(*g).or_insert(next);
        }
        for (h, _) in &f.tracks {
            let next = tracks.len();
            tracks.entry(*h).or_insert(next);
        }
    }
    (truth, tracks)
}

/// IDTP: the one-to-one pairing of truth and track identities that maximises the frames in
/// which they lie within the threshold (TrackEval's `Identity`, which minimises IDFN + IDFP).
fn identity_tp(frames: &[MotFrame], similarities: &[Vec<f64>]) -> usize {
    let (truth_ids, track_ids) = id_indices(frames);
    let mut overlap: BTreeMap<(usize, usize), i64> = BTreeMap::new();
    for (f, sim) in frames.iter().zip(similarities) {
        for (i, (g, _)) in f.truth.iter().enumerate() {
            for (j, (h, _)) in f.tracks.iter().enumerate() {
                if sim[i * f.tracks.len() + j] >= THRESHOLD {
                    *overlap.entry((truth_ids[g], track_ids[h])).or_default() += 1;
                }
            }
        }
    }
    if overlap.is_empty() {
        return 0;
    }
    let n = truth_ids.len().max(track_ids.len());
    let mut weights = Matrix::new(n, n, 0i64);
    for (&(g, h), &k) in &overlap {
        weights[(g, h)] = k;
    }
    kuhn_munkres(&weights).0 as usize
}

/// HOTA's per-alpha TP, FN, FP, association sums and localisation sums (TrackEval's `HOTA`).
fn hota(frames: &[MotFrame], similarities: &[Vec<f64>], t: &mut Tally) {
    let (truth_ids, track_ids) = id_indices(frames);
    let (mut truth_count, mut track_count) = (vec![0.0; truth_ids.len()], vec![0.0; track_ids.len()]);
    // Each pair of identities' summed per-frame Jaccard similarity.
    let mut potential: HashMap<(usize, usize), f64> = HashMap::new();
    for (f, sim) in frames.iter().zip(similarities) {
        let (rows, columns) = (f.truth.len(), f.tracks.len());
        let row_sum: Vec<f64> = (0..rows).map(|i| sim[i * columns..(i + 1) * columns].iter().sum()).collect();
        let column_sum: Vec<f64> = (0..columns).map(|j| (0..rows).map(|i| sim[i * columns + j]).sum()).collect();
        for (i, (g, _)) in f.truth.iter().enumerate() {
            for (j, (h, _)) in f.tracks.iter().enumerate() {
                let s = sim[i * columns + j];
                let denominator = column_sum[j] + row_sum[i] - s;
                if denominator > EPS {
                    *potential.entry((truth_ids[g], track_ids[h])).or_default() += s / denominator;
                }
            }
        }
        f.truth.iter().for_each(|(g, _)| truth_count[truth_ids[g]] += 1.0);
        f.tracks.iter().for_each(|(h, _)| track_count[track_ids[h]] += 1.0);
    }
    let alignment = |g: usize, h: usize| {
        let p = potential.get(&(g, h)).copied().unwrap_or(0.0);
        p / (truth_count[g] + track_count[h] - p)
    };
    let mut matches: Vec<HashMap<(usize, usize), f64>> = vec![HashMap::new(); ALPHAS];
    for (f, sim) in frames.iter().zip(similarities) {
        let (rows, columns) = (f.truth.len(), f.tracks.len());
        if rows == 0 || columns == 0 {
            for a in 0..ALPHAS {
                t.fp[a] += columns;
                t.fn_[a] += rows;
            }
            continue;
        }
        let pairs = max_score_pairs(rows, columns, |i, j| {
            alignment(truth_ids[&f.truth[i].0], track_ids[&f.tracks[j].0]) * sim[i * columns + j]
        });
        for (a, matches) in matches.iter_mut().enumerate() {
            let mut k = 0;
            for &(i, j, _) in &pairs {
                let s = sim[i * columns + j];
                if s >= alpha(a) - EPS {
                    k += 1;
                    t.loc[a] += s;
                    *matches.entry((truth_ids[&f.truth[i].0], track_ids[&f.tracks[j].0])).or_default() += 1.0;
                }
            }
            t.tp[a] += k;
            t.fn_[a] += rows - k;
            t.fp[a] += columns - k;
        }
    }
    for (a, matches) in matches.iter().enumerate() {
        for (&(g, h), &n) in matches {
            t.ass_a[a] += n * n / (truth_count[g] + track_count[h] - n).max(1.0);
            t.ass_re[a] += n * n / truth_count[g].max(1.0);
            t.ass_pr[a] += n * n / track_count[h].max(1.0);
        }
    }
}

/// The labelled frames of `seq` as [`MotFrame`]s: its annotations with their `identities`
/// (`Sequence::identities`), and the confirmed `tracks` of those frames (DROW-frame positions);
/// `class` keeps the annotations of one class and the tracks whose likeliest foreground class it
/// is, `None` keeps all (class-agnostic).
pub fn labelled_frames(seq: &Sequence, identities: &BTreeMap<u64, FrameIds>, tracks: &[&TrackRecord], class: Option<Class>) -> Vec<MotFrame> {
    let mut by_seq: BTreeMap<u64, Vec<&TrackRecord>> = BTreeMap::new();
    for t in tracks.iter().filter(|t| t.state == TrackState::Confirmed) {
        by_seq.entry(t.seq).or_default().push(t);
    }
    let keeps = |c: Class| class.is_none_or(|k| k == c);
    seq.labels
        .iter()
        .map(|(s, labels)| {
            let ids = identities.get(s);
            let truth = Class::FOREGROUND
                .into_iter()
                .filter(|c| keeps(*c))
                .flat_map(|c| {
                    let ids = ids.map_or(&[][..], |f| f.of(c));
                    ids.iter().zip(labels.of(c)).map(|(id, &(r, phi))| {
                        let (x, y) = rphi_to_xy(r, phi);
                        (*id, [x, y])
                    })
                })
                .collect();
            let tracks = by_seq
                .get(s)
                .map_or(&[][..], Vec::as_slice)
                .iter()
                .filter(|t| keeps(Class::likeliest_foreground(&t.probs)))
                .map(|t| (t.id, [t.x, t.y]))
                .collect();
            MotFrame { truth, tracks }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(truth: &[(u64, f64)], tracks: &[(u64, f64)]) -> MotFrame {
        MotFrame { truth: truth.iter().map(|&(id, x)| (id, [x, 0.0])).collect(), tracks: tracks.iter().map(|&(id, x)| (id, [x, 0.0])).collect() }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn perfect_tracking_scores_one_and_hota_drops_only_past_the_offset() {
        // Similarity 1 - 0.07 / 1 = 0.93 for truth 1 and 1 for truth 2: every alpha up to 0.90
        // matches both, alpha 0.95 only truth 2 (one TP of three objects, DetA 1/3).
        let frames: Vec<MotFrame> = (0..10).map(|k| frame(&[(1, k as f64 * 0.1), (2, 5.0)], &[(7, k as f64 * 0.1 + 0.07), (8, 5.0)])).collect();
        let m = mot_metrics(&frames, 0.5);
        assert_eq!((m.truths, m.tracks, m.matches, m.misses, m.false_positives, m.id_switches), (20, 20, 20, 0, 0, 0));
        assert_eq!((m.mota, m.idf1), (1.0, 1.0));
        assert!(close(m.motp_m, 0.035) && close(m.motp, 0.965), "{m:?}");
        assert!(close(m.hota, (18.0 + (1.0f64 / 3.0).sqrt()) / 19.0), "{m:?}");
        assert!(close(m.deta, (18.0 + 1.0 / 3.0) / 19.0) && close(m.assa, 1.0));
        assert!(close(m.loca, (18.0 * 0.965 + 1.0) / 19.0));
        assert!(close(m.hota_alpha[17], 1.0) && close(m.hota_alpha[18], (1.0f64 / 3.0).sqrt()));
    }

    #[test]
    fn a_switch_a_miss_and_a_false_positive_are_counted_once_each() {
        let frames = vec![
            frame(&[(1, 0.0)], &[(10, 0.0)]),
            frame(&[(1, 0.0)], &[(10, 0.0)]),
            // The track is lost: a miss, and a stray track far away: a false positive.
            frame(&[(1, 0.0)], &[(11, 3.0)]),
            // A new track takes the truth over: an identity switch.
            frame(&[(1, 0.0)], &[(12, 0.1)]),
            frame(&[(1, 0.0)], &[(12, 0.1)]),
        ];
        let m = mot_metrics(&frames, 0.5);
        assert_eq!((m.truths, m.matches, m.misses, m.false_positives, m.id_switches), (5, 4, 1, 1, 1));
        assert!(close(m.mota, 1.0 - 3.0 / 5.0));
        // IDF1: truth 1 pairs with track 10 or 12 (2 frames each): IDTP 2 of 5 truths, 5 tracks.
        assert_eq!((m.idtp, m.idfn, m.idfp), (2, 3, 3));
        assert!(close(m.idf1, 0.4));
    }

    #[test]
    fn one_truth_split_between_two_tracks_halves_association() {
        // Exact positions, track 10 for two frames and track 11 for two: DetA 1 at every alpha;
        // each identity pair has TPA 2, FNA 2, FPA 0: AssA = AssRe = 1/2, AssPr = 1.
        let frames = vec![
            frame(&[(1, 0.0)], &[(10, 0.0)]),
            frame(&[(1, 1.0)], &[(10, 1.0)]),
            frame(&[(1, 2.0)], &[(11, 2.0)]),
            frame(&[(1, 3.0)], &[(11, 3.0)]),
        ];
        let m = mot_metrics(&frames, 0.5);
        assert!(close(m.deta, 1.0) && close(m.assa, 0.5) && close(m.hota, 0.5f64.sqrt()) && close(m.loca, 1.0), "{m:?}");
        assert!(close(m.detre, 1.0) && close(m.detpr, 1.0) && close(m.assre, 0.5) && close(m.asspr, 1.0), "{m:?}");
        assert_eq!(m.id_switches, 1);
        assert!(close(m.mota, 0.75) && close(m.idf1, 0.5));
    }

    #[test]
    fn hota_pairs_by_alignment_and_an_alpha_without_matches_has_loca_one() {
        // Track 10 follows truth 1 at 0.17 m (similarity 0.83) in all four frames; in the last a
        // newcomer sits on the truth (similarity 1). Alignment x similarity keeps track 10
        // (0.76 x 0.83 against 0.125 x 1). Alphas 0.05..0.80 (16): 4 TPs, 1 FP, AssA 1; alphas
        // 0.85..0.95 (3): no TP (the pair made is too far), HOTA 0, LocA 1 (TrackEval's).
        let mut frames: Vec<MotFrame> = (0..3).map(|_| frame(&[(1, 0.0)], &[(10, 0.17)])).collect();
        frames.push(frame(&[(1, 0.0)], &[(10, 0.17), (11, 0.0)]));
        let m = mot_metrics(&frames, 0.5);
        assert!(close(m.hota, 16.0 * 0.8f64.sqrt() / 19.0), "{m:?}");
        assert!(close(m.deta, 16.0 * 0.8 / 19.0) && close(m.assa, 16.0 / 19.0), "{m:?}");
        assert!(close(m.loca, (16.0 * 0.83 + 3.0) / 19.0), "{m:?}");
        assert_eq!((m.matches, m.false_positives, m.id_switches), (4, 1, 0));
    }

    #[test]
    fn continuity_beats_a_closer_newcomer() {
        // Track 10 follows truth 1; a second track comes closer, but within the radius last
        // frame's match stands: no switch, the newcomer is a false positive.
        let frames = vec![frame(&[(1, 0.0)], &[(10, 0.3)]), frame(&[(1, 0.0)], &[(10, 0.3), (11, 0.05)])];
        let m = mot_metrics(&frames, 0.5);
        assert_eq!((m.id_switches, m.false_positives, m.matches), (0, 1, 2));
    }

    #[test]
    fn continuity_holds_for_last_frames_matches_only() {
        // TrackEval's rule: a frame where track 10 is out of the radius ends the continuity, so
        // the closer newcomer wins the next frame: a switch (the last track was 10).
        let lost = vec![
            frame(&[(1, 0.0)], &[(10, 0.0)]),
            frame(&[(1, 0.0)], &[(10, 0.6)]),
            frame(&[(1, 0.0)], &[(10, 0.3), (11, 0.05)]),
        ];
        let m = mot_metrics(&lost, 0.5);
        assert_eq!((m.id_switches, m.matches, m.misses, m.false_positives), (1, 2, 1, 2));
        // A frame without any track leaves the previous one's matches standing (TrackEval skips
        // it): track 10 keeps the truth.
        let empty = vec![frame(&[(1, 0.0)], &[(10, 0.0)]), frame(&[(1, 0.0)], &[]), frame(&[(1, 0.0)], &[(10, 0.3), (11, 0.05)])];
        let m = mot_metrics(&empty, 0.5);
        assert_eq!((m.id_switches, m.matches, m.misses, m.false_positives), (0, 2, 1, 1));
    }

    #[test]
    fn clear_maximises_similarity_not_the_number_of_pairs() {
        // Similarities (radius 0.5: 1 - d): truths 1, 2, 3 against tracks 10, 11, 12 are
        // [1, .55, 0], [.55, 1, .55], [.55, 0, 0]. Three pairs are possible (1.65 in all), two
        // exact ones sum higher (2.0): TrackEval makes two, one miss and one false positive.
        let frames = vec![frame(&[(1, 0.0), (2, 0.45), (3, -0.45)], &[(10, 0.0), (11, 0.45), (12, 0.9)])];
        let m = mot_metrics(&frames, 0.5);
        assert_eq!((m.matches, m.misses, m.false_positives), (2, 1, 1));
        assert!(close(m.motp, 1.0) && close(m.motp_m, 0.0));
    }

    #[test]
    fn sequences_are_matched_apart_and_combined_as_trackeval_does() {
        // The same identities in two sequences are different objects: no switch across them.
        let a: Vec<MotFrame> = (0..4).map(|_| frame(&[(1, 0.0)], &[(10, 0.0)])).collect();
        let b: Vec<MotFrame> = (0..4).map(|_| frame(&[(1, 0.0)], &[(20, 0.0)])).collect();
        let m = mot_metrics_of_sequences(&[a.clone(), b], 0.5);
        assert_eq!((m.id_switches, m.idtp, m.frames), (0, 8, 8));
        assert!(close(m.hota, 1.0) && close(m.idf1, 1.0));
        // AssA weighted by TP: a split sequence (AssA 1/2, 4 TPs) and a perfect one (1, 4 TPs).
        let split = vec![
            frame(&[(1, 0.0)], &[(10, 0.0)]),
            frame(&[(1, 0.0)], &[(10, 0.0)]),
            frame(&[(1, 0.0)], &[(11, 0.0)]),
            frame(&[(1, 0.0)], &[(11, 0.0)]),
        ];
        let m = mot_metrics_of_sequences(&[split, a], 0.5);
        assert!(close(m.assa, 0.75) && close(m.hota, 0.75f64.sqrt()) && close(m.deta, 1.0), "{m:?}");
    }

    #[test]
    fn similarity_is_one_half_at_the_radius() {
        assert_eq!(similarity(&[0.0, 0.0], &[0.3, 0.4], 0.5), 0.5);
        assert_eq!(similarity(&[0.0, 0.0], &[3.0, 4.0], 0.5), 0.0);
        assert!(close(alpha(0), 0.05) && close(alpha(ALPHAS - 1), 0.95));
    }

    #[test]
    fn no_truth_gives_undefined_accuracy_not_a_panic() {
        let m = mot_metrics(&[frame(&[], &[(1, 0.0)])], 0.5);
        assert!(m.mota.is_nan() && m.false_positives == 1 && m.idf1 == 0.0);
        assert!(m.hota == 0.0 && m.deta == 0.0 && m.loca == 1.0, "{m:?}");
        let m = mot_metrics(&[], 0.5);
        assert!(m.mota.is_nan() && m.idf1.is_nan() && m.hota.is_nan() && m.loca.is_nan());
        let m = mot_metrics(&[frame(&[(1, 0.0)], &[])], 0.5);
        assert!(m.mota == 0.0 && m.hota == 0.0 && m.motp.is_nan());
    }
}
