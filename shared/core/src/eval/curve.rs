//! Precision-recall at every threshold, with optimal one-to-one matching per frame, and the
//! paper's summary numbers (AUC, peak-F1, EER). All arithmetic in float64.

/// A ground-truth object: frame id and DROW x/y.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Label {
    /// Frame it belongs to (any id; equal ids are the same frame).
    pub frame: usize,
    /// DROW x, metres.
    pub x: f64,
    /// DROW y, metres.
    pub y: f64,
}

/// A detection with the score it is ranked by.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scored {
    /// Frame it belongs to. A frame without labels is a labelled empty frame: its
    /// detections are false positives.
    pub frame: usize,
    /// DROW x, metres.
    pub x: f64,
    /// DROW y, metres.
    pub y: f64,
    /// Ranking score (higher is more confident); finite.
    pub score: f64,
}

/// Precision and recall after accepting each detection in turn, highest score first.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PrCurve {
    /// Score of the detection accepted at each step (descending).
    pub threshold: Vec<f64>,
    /// Matched labels / all labels after each step (NaN when there are no labels).
    pub recall: Vec<f64>,
    /// Matched detections / accepted detections after each step.
    pub precision: Vec<f64>,
    /// Number of labels.
    pub n_labels: usize,
    /// The detection (index into the input) accepted at each step.
    pub accepted: Vec<usize>,
    /// Whether that step added a true positive. The matching only re-routes earlier matches,
    /// never drops them, so the detections flagged here are exactly the matched ones at
    /// every threshold.
    pub true_positive: Vec<bool>,
}

/// AUC, peak-F1 and EER of a curve, as fractions; `None` where undefined (no labels, no
/// detections, or — for the EER — no true positive at all).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Metrics {
    /// Area under the precision-recall curve.
    pub auc: Option<f64>,
    /// Maximum of `2PR / (P + R)`.
    pub peak_f1: Option<f64>,
    /// Equal error rate point, `(P + R) / 2` where `|P - R|` is smallest.
    pub eer: Option<f64>,
}

/// Accepts detections in descending score (among equal scores, the one later in the input
/// first) and records precision and recall after each. A detection may match a label of
/// its frame within `radius` metres (distance `<=` radius); after every acceptance the
/// number of true positives is the size of a maximum one-to-one matching, which one
/// augmenting-path search from the new detection keeps exact.
pub fn pr_curve(detections: &[Scored], labels: &[Label], radius: f64) -> PrCurve {
    let mut order: Vec<usize> = (0..detections.len()).collect();
    // `+ 0.0` makes -0 equal to 0, as a plain comparison does.
    order.sort_by(|&a, &b| (detections[b].score + 0.0).total_cmp(&(detections[a].score + 0.0)).then(b.cmp(&a)));

    // Labels grouped by frame, frames as dense indices.
    let mut frames: Vec<usize> = labels.iter().map(|l| l.frame).collect();
    frames.sort_unstable();
    frames.dedup();
    let mut by_frame: Vec<usize> = (0..labels.len()).collect();
    by_frame.sort_by_key(|&i| labels[i].frame);
    let mut frame_start = vec![0usize; frames.len() + 1];
    for l in labels {
        frame_start[frames.binary_search(&l.frame).expect("own frame") + 1] += 1;
    }
    for f in 0..frames.len() {
        frame_start[f + 1] += frame_start[f];
    }

    let mut matcher = Matcher {
        label_of_slot: by_frame,
        matched_det: vec![usize::MAX; labels.len()],
        visited: vec![0; labels.len()],
        stamp: 0,
        adjacency: Vec::with_capacity(detections.len()),
    };
    let n = detections.len();
    let mut curve = PrCurve {
        threshold: Vec::with_capacity(n),
        recall: Vec::with_capacity(n),
        precision: Vec::with_capacity(n),
        n_labels: labels.len(),
        accepted: Vec::with_capacity(n),
        true_positive: Vec::with_capacity(n),
    };
    let mut tp = 0usize;
    for (accepted, &i) in order.iter().enumerate() {
        let d = &detections[i];
        let mut near = Vec::new();
        if let Ok(f) = frames.binary_search(&d.frame) {
            for slot in frame_start[f]..frame_start[f + 1] {
                let l = &labels[matcher.label_of_slot[slot]];
                // As scipy's cdist: sqrt of the summed squares.
                if ((d.x - l.x) * (d.x - l.x) + (d.y - l.y) * (d.y - l.y)).sqrt() <= radius {
                    near.push(slot);
                }
            }
        }
        matcher.adjacency.push(near);
        let matched = matcher.augment_from(accepted);
        tp += usize::from(matched);
        curve.accepted.push(i);
        curve.true_positive.push(matched);
        curve.threshold.push(d.score);
        curve.precision.push(tp as f64 / (accepted + 1) as f64);
        curve.recall.push(if labels.is_empty() { f64::NAN } else { tp as f64 / labels.len() as f64 });
    }
    curve
}

/// Maximum bipartite matching between accepted detections and label slots (Kuhn).
struct Matcher {
    label_of_slot: Vec<usize>,
    /// Per slot: the accepted detection matched to it, or `usize::MAX`.
    matched_det: Vec<usize>,
    visited: Vec<u32>,
    stamp: u32,
    /// Per accepted detection (in acceptance order): the slots within the radius.
    adjacency: Vec<Vec<usize>>,
}

impl Matcher {
    fn augment_from(&mut self, det: usize) -> bool {
        if self.adjacency[det].is_empty() {
            return false;
        }
        self.stamp += 1;
        self.try_det(det)
    }

    fn try_det(&mut self, det: usize) -> bool {
        for k in 0..self.adjacency[det].len() {
            let slot = self.adjacency[det][k];
            if self.visited[slot] == self.stamp {
                continue;
            }
            self.visited[slot] = self.stamp;
            let other = self.matched_det[slot];
            if other == usize::MAX || self.try_det(other) {
                self.matched_det[slot] = det;
                return true;
            }
        }
        false
    }
}

impl PrCurve {
    /// Whether the metrics are defined (labels and detections exist).
    fn defined(&self) -> bool {
        self.n_labels > 0 && !self.recall.is_empty()
    }

    /// Area under the curve: trapezoids over the points sorted by recall, then precision.
    pub fn auc(&self) -> Option<f64> {
        if !self.defined() {
            return None;
        }
        let mut pts: Vec<(f64, f64)> = self.recall.iter().copied().zip(self.precision.iter().copied()).collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        Some(pts.windows(2).map(|w| (w[1].0 - w[0].0) * (w[1].1 + w[0].1) / 2.0).sum())
    }

    /// Maximum F1 over all thresholds.
    pub fn peak_f1(&self) -> Option<f64> {
        self.peak_f1_step().map(|i| self.f1(i))
    }

    /// The step with the maximum F1 (the first of equal ones): the operating point.
    pub fn peak_f1_step(&self) -> Option<usize> {
        if !self.defined() {
            return None;
        }
        (0..self.recall.len()).reduce(|best, i| if self.f1(i) > self.f1(best) { i } else { best })
    }

    fn f1(&self, i: usize) -> f64 {
        let (r, p) = (self.recall[i], self.precision[i]);
        2.0 * p * r / (p + r).clamp(1e-16, 2.0 + 1e-16)
    }

    /// Equal error rate: from the first point with a true positive on, the first point where
    /// `|P - R|` is smallest, as `(P + R) / 2`.
    pub fn eer(&self) -> Option<f64> {
        if !self.defined() {
            return None;
        }
        let first = self.precision.iter().position(|&p| p != 0.0)?;
        let mut best = first;
        for i in first + 1..self.precision.len() {
            if (self.precision[i] - self.recall[i]).abs() < (self.precision[best] - self.recall[best]).abs() {
                best = i;
            }
        }
        Some((self.precision[best] + self.recall[best]) / 2.0)
    }

    /// All three summary numbers.
    pub fn metrics(&self) -> Metrics {
        Metrics { auc: self.auc(), peak_f1: self.peak_f1(), eer: self.eer() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn label(frame: usize, x: f64) -> Label {
        Label { frame, x, y: 0.0 }
    }
    fn det(frame: usize, x: f64, score: f64) -> Scored {
        Scored { frame, x, y: 0.0, score }
    }

    #[test]
    fn perfect_detector_scores_reference_auc() {
        let labels: Vec<Label> = (0..10).map(|f| label(f, f as f64)).collect();
        let dets: Vec<Scored> = (0..10).map(|f| det(f, f as f64 + 0.1, 0.5 + f as f64 * 0.01)).collect();
        let c = pr_curve(&dets, &labels, 0.5);
        assert_eq!(c.precision, vec![1.0; 10]);
        assert_eq!(c.recall.last(), Some(&1.0));
        let m = c.metrics();
        // Starting at recall 0.1 the trapezoids cover 0.9; the reference does not add (0, 1).
        assert!((m.auc.unwrap() - 0.9).abs() < 1e-12, "{m:?}");
        assert_eq!((m.peak_f1, m.eer), (Some(1.0), Some(1.0)));
    }

    #[test]
    fn one_to_one_with_duplicates_and_rematching() {
        // Frame 0: labels at 0 and 1. Detection A (0.5) is within 0.6 of both, B (0.9)
        // only of label 1 — accepting B after A must re-match A to label 0.
        let labels = [label(0, 0.0), label(0, 1.0)];
        let dets = [det(0, 0.5, 0.9), det(0, 1.05, 0.8), det(0, 1.0, 0.7)];
        let c = pr_curve(&dets, &labels, 0.6);
        assert_eq!(c.threshold, vec![0.9, 0.8, 0.7]);
        assert_eq!(c.recall, vec![0.5, 1.0, 1.0]);
        assert_eq!(c.precision, vec![1.0, 1.0, 2.0 / 3.0], "the duplicate is a false positive");
        assert_eq!((&c.accepted[..], &c.true_positive[..]), (&[0, 1, 2][..], &[true, true, false][..]));
        assert_eq!(c.peak_f1_step(), Some(1));
    }

    #[test]
    fn ties_accept_the_later_detection_first_and_radius_is_inclusive() {
        let labels = [label(0, 0.0)];
        // Same score: the later (the miss) is accepted first.
        let dets = [det(0, 0.5, 0.5), det(0, 3.0, 0.5)];
        let c = pr_curve(&dets, &labels, 0.5);
        assert_eq!(c.precision, vec![0.0, 0.5]);
        assert_eq!(c.recall, vec![0.0, 1.0]);
        // EER skips the leading point without a true positive.
        assert_eq!(c.eer(), Some(0.75));
    }

    #[test]
    fn empty_frames_count_false_positives_and_no_labels_is_undefined() {
        let labels = [label(0, 0.0)];
        let dets = [det(7, 0.0, 0.9), det(0, 0.0, 0.1)];
        let c = pr_curve(&dets, &labels, 0.5);
        assert_eq!(c.precision, vec![0.0, 0.5]);
        let none = pr_curve(&dets, &[], 0.5);
        assert!(none.recall.iter().all(|r| r.is_nan()));
        assert_eq!(none.metrics(), Metrics::default());
        assert_eq!(pr_curve(&[], &labels, 0.5).metrics(), Metrics::default());
        // No true positive at all: AUC 0, no EER.
        let miss = pr_curve(&[det(0, 5.0, 0.3)], &labels, 0.5).metrics();
        assert_eq!((miss.auc, miss.peak_f1, miss.eer), (Some(0.0), Some(0.0), None));
    }

    #[test]
    fn matching_is_maximum_against_brute_force() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for _ in 0..50 {
            let labels: Vec<Label> = (0..5).map(|_| label(0, rng.random_range(0.0..3.0))).collect();
            let dets: Vec<Scored> = (0..6).map(|_| det(0, rng.random_range(0.0..3.0), rng.random_range(0.0..1.0))).collect();
            let c = pr_curve(&dets, &labels, 0.4);
            let mut order: Vec<usize> = (0..6).collect();
            order.sort_by(|&a, &b| dets[b].score.total_cmp(&dets[a].score));
            for k in 1..=6 {
                // Largest matching by trying every assignment of accepted detections.
                let acc = &order[..k];
                fn best(acc: &[usize], used: u32, d: &[Scored], l: &[Label], r: f64) -> usize {
                    let Some((&first, rest)) = acc.split_first() else { return 0 };
                    let mut b = best(rest, used, d, l, r);
                    for (j, lab) in l.iter().enumerate() {
                        if used & (1 << j) == 0 && (d[first].x - lab.x).abs() <= r {
                            b = b.max(1 + best(rest, used | (1 << j), d, l, r));
                        }
                    }
                    b
                }
                let m = best(acc, 0, &dets, &labels, 0.4);
                assert_eq!(c.recall[k - 1], m as f64 / 5.0);
                assert_eq!(c.true_positive[..k].iter().filter(|&&t| t).count(), m);
            }
        }
    }
}
