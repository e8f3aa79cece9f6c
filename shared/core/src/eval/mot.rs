//! Tracking metrics over frames with ground-truth identities, objects matched by Euclidean
//! distance within a radius (0.5 m):
//! - CLEAR-MOT (Bernardin and Stiefelhagen, 2008): per frame, a truth keeps the track it was
//!   matched to in the last frame while that track is still within the radius; the others are
//!   matched by the cheapest one-to-one assignment within the radius. A truth matched to another
//!   track than the last one it had is an identity switch. MOTA = 1 - (misses + false positives +
//!   switches) / truths; MOTP is the mean distance of the matches, metres.
//! - IDF1 (Ristani et al., 2016): truth and track identities paired once over the whole sequence
//!   by the assignment that maximises the frames they coincide (IDTP); IDF1 = 2 IDTP / (2 IDTP +
//!   IDFP + IDFN).
//!
//! The matching is [`crate::assignment`], the tracker's; the identity pairing `pathfinding`'s
//! Kuhn-Munkres.

use crate::dataset::{Class, FrameIds, Sequence};
use crate::geometry::rphi_to_xy;
use crate::track::{TrackRecord, TrackState};
use crate::assignment::assign_within;
use pathfinding::prelude::{kuhn_munkres, Matrix};
use std::collections::{BTreeMap, HashMap};

/// One frame: the true objects and the tracks, each with its identity and its position (any
/// common metric frame).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MotFrame {
    pub truth: Vec<(u64, [f64; 2])>,
    pub tracks: Vec<(u64, [f64; 2])>,
}

/// The metrics of a set of frames.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct MotMetrics {
    pub frames: usize,
    pub truths: usize,
    pub matches: usize,
    pub misses: usize,
    pub false_positives: usize,
    pub id_switches: usize,
    pub mota: f64,
    pub motp_m: f64,
    pub idtp: usize,
    pub idfp: usize,
    pub idfn: usize,
    pub idf1: f64,
}

fn distance(a: &[f64; 2], b: &[f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// CLEAR-MOT and IDF1 of `frames` (in time order) at `radius` metres.
pub fn mot_metrics(frames: &[MotFrame], radius: f64) -> MotMetrics {
    let mut m = MotMetrics { frames: frames.len(), ..Default::default() };
    let mut last_match: HashMap<u64, u64> = HashMap::new();
    let mut distance_sum = 0.0;
    for frame in frames {
        m.truths += frame.truth.len();
        let mut truth_used = vec![false; frame.truth.len()];
        let mut track_used = vec![false; frame.tracks.len()];
        let mut matched: Vec<(usize, usize)> = Vec::new();
        // Continuity first: a truth keeps last frame's track while it is within the radius.
        for (i, (gid, g)) in frame.truth.iter().enumerate() {
            if let Some(h) = last_match.get(gid) {
                if let Some(j) = frame.tracks.iter().position(|(hid, p)| hid == h && distance(g, p) <= radius) {
                    if !track_used[j] {
                        truth_used[i] = true;
                        track_used[j] = true;
                        matched.push((i, j));
                    }
                }
            }
        }
        let rows: Vec<usize> = (0..frame.truth.len()).filter(|&i| !truth_used[i]).collect();
        let cols: Vec<usize> = (0..frame.tracks.len()).filter(|&j| !track_used[j]).collect();
        let pairs = assign_within(rows.len(), cols.len(), radius, |a, b| distance(&frame.truth[rows[a]].1, &frame.tracks[cols[b]].1));
        for (a, b) in pairs.iter().enumerate().filter_map(|(a, b)| Some((a, (*b)?))) {
            let (i, j) = (rows[a], cols[b]);
            if last_match.get(&frame.truth[i].0).is_some_and(|h| *h != frame.tracks[j].0) {
                m.id_switches += 1;
            }
            matched.push((i, j));
        }
        for &(i, j) in &matched {
            last_match.insert(frame.truth[i].0, frame.tracks[j].0);
            distance_sum += distance(&frame.truth[i].1, &frame.tracks[j].1);
        }
        m.matches += matched.len();
        m.misses += frame.truth.len() - matched.len();
        m.false_positives += frame.tracks.len() - matched.len();
    }
    m.mota = if m.truths == 0 { f64::NAN } else { 1.0 - (m.misses + m.false_positives + m.id_switches) as f64 / m.truths as f64 };
    m.motp_m = if m.matches == 0 { f64::NAN } else { distance_sum / m.matches as f64 };
    identity_scores(frames, radius, &mut m);
    m
}

/// IDTP, IDFP, IDFN and IDF1: the one-to-one pairing of truth and track identities that
/// maximises the frames in which they lie within `radius`.
fn identity_scores(frames: &[MotFrame], radius: f64, m: &mut MotMetrics) {
    let mut overlap: BTreeMap<(u64, u64), i64> = BTreeMap::new();
    let (mut truth_ids, mut track_ids) = (BTreeMap::new(), BTreeMap::new());
    let mut detections = 0usize;
    for frame in frames {
        detections += frame.tracks.len();
        for (g, _) in &frame.truth {
            let next = truth_ids.len();
            truth_ids.entry(*g).or_insert(next);
        }
        for (h, _) in &frame.tracks {
            let next = track_ids.len();
            track_ids.entry(*h).or_insert(next);
        }
        for (g, gp) in &frame.truth {
            for (h, hp) in &frame.tracks {
                if distance(gp, hp) <= radius {
                    *overlap.entry((*g, *h)).or_default() += 1;
                }
            }
        }
    }
    let n = truth_ids.len().max(track_ids.len());
    let mut idtp = 0;
    if n > 0 && !overlap.is_empty() {
        let mut weights = Matrix::new(n, n, 0i64);
        for ((g, h), k) in &overlap {
            weights[(truth_ids[g], track_ids[h])] = *k;
        }
        idtp = kuhn_munkres(&weights).0 as usize;
    }
    m.idtp = idtp;
    m.idfn = m.truths - idtp;
    m.idfp = detections - idtp;
    let denominator = 2 * idtp + m.idfp + m.idfn;
    m.idf1 = if denominator == 0 { f64::NAN } else { 2.0 * idtp as f64 / denominator as f64 };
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

    #[test]
    fn perfect_tracking_scores_one() {
        let frames: Vec<MotFrame> = (0..10).map(|k| frame(&[(1, k as f64 * 0.1), (2, 5.0)], &[(7, k as f64 * 0.1 + 0.05), (8, 5.0)])).collect();
        let m = mot_metrics(&frames, 0.5);
        assert_eq!((m.truths, m.matches, m.misses, m.false_positives, m.id_switches), (20, 20, 0, 0, 0));
        assert_eq!((m.mota, m.idf1), (1.0, 1.0));
        assert!((m.motp_m - 0.025).abs() < 1e-12);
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
        assert!((m.mota - (1.0 - 3.0 / 5.0)).abs() < 1e-12);
        // IDF1: truth 1 pairs with track 10 or 12 (2 frames each): IDTP 2 of 5 truths, 5 tracks.
        assert_eq!((m.idtp, m.idfn, m.idfp), (2, 3, 3));
        assert!((m.idf1 - 0.4).abs() < 1e-12);
    }

    #[test]
    fn continuity_beats_a_closer_newcomer() {
        // Track 10 follows truth 1; a second track comes closer, but within the radius the old
        // match stands: no switch (CLEAR-MOT's rule), the newcomer is a false positive.
        let frames = vec![frame(&[(1, 0.0)], &[(10, 0.3)]), frame(&[(1, 0.0)], &[(10, 0.3), (11, 0.05)])];
        let m = mot_metrics(&frames, 0.5);
        assert_eq!((m.id_switches, m.false_positives, m.matches), (0, 1, 2));
    }

    #[test]
    fn no_truth_gives_undefined_accuracy_not_a_panic() {
        let m = mot_metrics(&[frame(&[], &[(1, 0.0)])], 0.5);
        assert!(m.mota.is_nan() && m.false_positives == 1 && m.idf1 == 0.0);
        let m = mot_metrics(&[], 0.5);
        assert!(m.mota.is_nan() && m.idf1.is_nan());
    }
}
