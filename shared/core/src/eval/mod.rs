//! Evaluation — the paper's evaluation protocol: precision-recall curves over all detection
//! thresholds, a detection being correct when it is matched one-to-one to a label of its
//! frame within a radius (0.5 m, and the stricter 0.3 m), summarised as AUC, peak-F1 and
//! EER per class (wheelchair, walker, person) and class-agnostic (all labels jointly, scored
//! by the foreground sum `p_wc + p_wa + p_wp`).
//!
//! Exactly the reference code's `prec_rec_2d`, `auc`, `peakf1` and `eer`
//! (`../shared/golden/README.md`, "Evaluation"), in float64. Note that its AUC integrates
//! from the first point's recall (no `(0, 1)` point is added), so a perfect detector on `N`
//! labels scores `(N - 1) / N`, while its peak-F1 and EER are 1.
//!
//! [`curve`] is the algorithm on plain frames/labels/scores; [`evaluate`] applies it to DROW
//! sequences and JSON-lines detections (what `drow eval` runs); `drow_plot::eval_plot` draws the
//! curves. [`mot`] scores tracks (CLEAR-MOT, IDF1, HOTA, as TrackEval defines them) against ground-truth identities.

pub mod curve;
pub mod mot;

pub use curve::{pr_curve, Label, Metrics, PrCurve, Scored};

use crate::dataset::{Class, Sequence};
use crate::detections::Detection;
use crate::error::{Error, Result};
use crate::adapt::Presence;
use crate::geometry::rphi_to_xy;
use crate::sensor::is_no_return;
use std::collections::HashMap;
use std::io::Write;

/// A box in the DROW frame (x right, y forward, metres) that limits scoring to the part of a
/// recording that was labelled. Some recordings label only one region (the Leigh files: only
/// the people inside it were extracted), so everything outside would count as false positives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Region {
    pub x: [f64; 2],
    pub y: [f64; 2],
}

impl Region {
    /// Parses `XMIN,XMAX,YMIN,YMAX`.
    pub fn parse(text: &str) -> Result<Region> {
        let bad = |why: &str| Error::Invalid(format!("region '{text}': {why} (expected XMIN,XMAX,YMIN,YMAX in metres)"));
        let v = text.split(',').map(|t| t.trim().parse::<f64>()).collect::<std::result::Result<Vec<f64>, _>>().map_err(|_| bad("not four numbers"))?;
        let [x0, x1, y0, y1] = v[..] else { return Err(bad("not four numbers")) };
        if !(x0.is_finite() && x1.is_finite() && y0.is_finite() && y1.is_finite()) || x0 >= x1 || y0 >= y1 {
            return Err(bad("need finite XMIN < XMAX and YMIN < YMAX"));
        }
        Ok(Region { x: [x0, x1], y: [y0, y1] })
    }

    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.x[0] && x <= self.x[1] && y >= self.y[0] && y <= self.y[1]
    }

    /// Drops the labels and the detections outside the region; returns how many of each.
    pub fn restrict(&self, sequences: &mut [Sequence], detections: &mut Vec<Detection>) -> (usize, usize) {
        let mut labels_out = 0;
        for s in sequences.iter_mut() {
            for frame in s.labels.values_mut() {
                for class in Class::FOREGROUND {
                    let kept = frame.of_mut(class);
                    let before = kept.len();
                    kept.retain(|&(r, phi)| {
                        let (x, y) = rphi_to_xy(r, phi);
                        self.contains(x, y)
                    });
                    labels_out += before - kept.len();
                }
            }
        }
        let before = detections.len();
        detections.retain(|d| self.contains(d.x, d.y));
        (labels_out, before - detections.len())
    }
}

/// Returns within this distance of a detection are the ones it stands on (a person's extent).
pub const MOVER_REACH_M: f64 = 0.35;
/// A detection stands on a mover when the spots of its returns were occupied in at most this
/// many of the recording's ten equal parts (median over those returns, [`Presence`]).
pub const MOVER_MAX_TENTHS: u32 = 3;

/// Leaves out the detections of people nobody labelled, for recordings that label only some of
/// the people (the Leigh files: only those in one region were extracted; a [`Region`] is a box
/// around the labels, which people walking past its edges still cross, and outside it a
/// correctly detected passer-by would count as a false positive). A detection is left out,
/// neither true nor false, when it is on a labelled frame, farther than `margin_m` from every
/// label of the frame (so it could not have been matched, and a second detection beside a
/// labelled person still counts), and the spots of the returns within [`MOVER_REACH_M`] of it
/// were occupied in at most [`MOVER_MAX_TENTHS`] of the recording's ten equal parts
/// ([`Presence`], cells of `cell_m`): something that came and went. A detection on a wall, on
/// furniture or on anything else that stays (a dark one too: it returns rarely, but all along),
/// or with no return near it, still counts. Nothing here reads a model: the evidence is the
/// scans. Returns how many were left out.
pub fn leave_out_unlabelled_movers(sequences: &[Sequence], detections: &mut Vec<Detection>, margin_m: f64, cell_m: f64) -> usize {
    let mut left_out = vec![false; detections.len()];
    for seq in sequences {
        let presence = Presence::new(seq, cell_m);
        let angles = seq.sensor.beam_angles();
        // Neighbouring detections stand on the same returns.
        let mut tenths: HashMap<(usize, usize), u32> = HashMap::new();
        for (k, d) in detections.iter().enumerate().filter(|(_, d)| d.sequence == seq.name) {
            let (Some(labels), Some(row)) = (seq.labels.get(&d.seq), seq.row_of_seq(d.seq)) else { continue };
            let labelled_near = labels.iter().any(|(_, (r, phi))| {
                let (x, y) = rphi_to_xy(r, phi);
                (x - d.x).hypot(y - d.y) <= margin_m
            });
            if labelled_near {
                continue;
            }
            let mut under: Vec<u32> = (seq.scans[row].ranges.iter().zip(&angles).enumerate())
                .filter(|(_, (r, phi))| {
                    let (x, y) = rphi_to_xy(**r as f64, **phi);
                    !is_no_return(**r) && (x - d.x).hypot(y - d.y) <= MOVER_REACH_M
                })
                .map(|(i, _)| *tenths.entry((row, i)).or_insert_with(|| presence.hit_tenths(row, i).unwrap_or(10)))
                .collect();
            if under.is_empty() {
                continue;
            }
            under.sort_unstable();
            left_out[k] = under[under.len() / 2] <= MOVER_MAX_TENTHS;
        }
    }
    let mut flags = left_out.iter();
    detections.retain(|_| !flags.next().copied().unwrap_or(false));
    left_out.iter().filter(|&&f| f).count()
}

/// What a curve is computed for: one class, or all classes jointly.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scope {
    /// One foreground class: its labels, scored by its probability.
    Class(Class),
    /// Every label, scored by the foreground sum.
    Agnostic,
}

impl Scope {
    /// Wheelchair, walker, person, agnostic: the order of every table and file.
    pub const ALL: [Scope; 4] = [Scope::Class(Class::Wheelchair), Scope::Class(Class::Walker), Scope::Class(Class::Person), Scope::Agnostic];

    /// `wheelchair`, `walker`, `person` or `agnostic`.
    pub fn name(self) -> &'static str {
        match self {
            Scope::Class(c) => c.name(),
            Scope::Agnostic => "agnostic",
        }
    }

    /// The score a detection is ranked by.
    pub fn score(self, probs: &[f64; 4]) -> f64 {
        match self {
            Scope::Class(c) => probs[c.index()],
            Scope::Agnostic => probs[1] + probs[2] + probs[3],
        }
    }

    fn includes(self, class: Class) -> bool {
        self == Scope::Agnostic || self == Scope::Class(class)
    }
}

/// One scope's curve and numbers.
#[derive(Clone, Debug)]
pub struct ScopeResult {
    /// Which class (or agnostic).
    pub scope: Scope,
    /// The full curve.
    pub curve: PrCurve,
    /// AUC, peak-F1, EER.
    pub metrics: Metrics,
}

/// Every scope at one matching radius.
#[derive(Clone, Debug)]
pub struct RadiusResult {
    /// Matching radius, metres.
    pub radius: f64,
    /// In [`Scope::ALL`] order.
    pub scopes: Vec<ScopeResult>,
}

/// The evaluation of a detection set against labelled sequences.
#[derive(Clone, Debug)]
pub struct EvalReport {
    /// Labelled frames over all sequences (a labelled frame may be empty).
    pub labelled_frames: usize,
    /// Detections on unlabelled frames, which were ignored.
    pub ignored_detections: usize,
    /// One result per radius, in the order asked for.
    pub radii: Vec<RadiusResult>,
    /// The scored detections as `(frame, x, y)`, which the curves' `accepted` indices name.
    pub detections: Vec<(usize, f64, f64)>,
}

/// One cell of the grid that [`EvalReport::hot_spots`] counts false positives in.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct HotSpot {
    /// Cell centre, DROW x/y in metres (a multiple of the cell size).
    pub x: f64,
    pub y: f64,
    /// False positives in the cell.
    pub false_positives: usize,
    /// Labelled frames they lie in.
    pub frames: usize,
    /// Their mean score.
    pub mean_score: f64,
}

/// Where one scope's false positives at its operating point are.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct HotSpots {
    pub radius: f64,
    pub class: &'static str,
    /// The peak-F1 threshold: detections scoring at least this are accepted.
    pub threshold: f64,
    pub accepted: usize,
    pub false_positives: usize,
    /// Cells with false positives, most first (ties: lower y, then lower x).
    pub cells: Vec<HotSpot>,
}

/// Scores `detections` against every labelled frame of `sequences` at each radius.
/// Labels are polar `(r, phi)`, turned into DROW x/y. A labelled frame without labels of a
/// class counts that class's detections there as false positives; detections on frames
/// that are not labelled are ignored. Errors: a detection naming a sequence not given, or a
/// `seq` that is not a scan of its sequence; two sequences with one name; a radius that is
/// not a positive number; non-finite detection values.
pub fn evaluate(sequences: &[Sequence], detections: &[Detection], radii: &[f64]) -> Result<EvalReport> {
    if let Some(r) = radii.iter().find(|r| !(r.is_finite() && **r > 0.0)) {
        return Err(Error::Invalid(format!("evaluation radius {r} (need a positive number of metres)")));
    }
    let mut by_name: HashMap<&str, usize> = HashMap::new();
    for (i, s) in sequences.iter().enumerate() {
        if let Some(j) = by_name.insert(s.name.as_str(), i) {
            return Err(Error::Invalid(format!(
                "two sequences are named '{}' ({} and {}); detections could not tell them apart",
                s.name,
                sequences[j].prefix.display(),
                s.prefix.display()
            )));
        }
    }
    // Frame ids: labelled frames numbered over all sequences.
    let mut frame_ids: HashMap<(usize, u64), usize> = HashMap::new();
    let mut labels: Vec<(Class, Label)> = Vec::new();
    for (si, s) in sequences.iter().enumerate() {
        for (&seq, frame_labels) in &s.labels {
            let frame = frame_ids.len();
            frame_ids.insert((si, seq), frame);
            for (class, (r, phi)) in frame_labels.iter() {
                let (x, y) = rphi_to_xy(r, phi);
                labels.push((class, Label { frame, x, y }));
            }
        }
    }
    let mut scored: Vec<(usize, &Detection)> = Vec::new();
    let mut ignored = 0;
    for (n, d) in detections.iter().enumerate() {
        let Some(&si) = by_name.get(d.sequence.as_str()) else {
            let mut known: Vec<&str> = by_name.keys().copied().collect();
            known.sort_unstable();
            return Err(Error::Invalid(format!(
                "detection {} names sequence '{}', which is not among the data (sequences: {})",
                n + 1,
                d.sequence,
                known.join(", ")
            )));
        };
        if !(d.x.is_finite() && d.y.is_finite() && d.probs.iter().all(|p| p.is_finite())) {
            return Err(Error::Invalid(format!("detection {} ({} seq {}) has a non-finite value", n + 1, d.sequence, d.seq)));
        }
        match frame_ids.get(&(si, d.seq)) {
            Some(&frame) => scored.push((frame, d)),
            None if sequences[si].row_of_seq(d.seq).is_some() => ignored += 1,
            None => {
                return Err(Error::Invalid(format!(
                    "detection {} names seq {} of '{}', which has no such scan",
                    n + 1,
                    d.seq,
                    d.sequence
                )))
            }
        }
    }
    let results = radii
        .iter()
        .map(|&radius| RadiusResult {
            radius,
            scopes: Scope::ALL
                .iter()
                .map(|&scope| {
                    let dets: Vec<Scored> =
                        scored.iter().map(|(frame, d)| Scored { frame: *frame, x: d.x, y: d.y, score: scope.score(&d.probs) }).collect();
                    let labs: Vec<Label> = labels.iter().filter(|(c, _)| scope.includes(*c)).map(|(_, l)| *l).collect();
                    let curve = pr_curve(&dets, &labs, radius);
                    ScopeResult { scope, metrics: curve.metrics(), curve }
                })
                .collect(),
        })
        .collect();
    Ok(EvalReport {
        labelled_frames: frame_ids.len(),
        ignored_detections: ignored,
        radii: results,
        detections: scored.iter().map(|(frame, d)| (*frame, d.x, d.y)).collect(),
    })
}

/// [`EvalReport::hot_spots`] as text: the `top` fullest cells of each scope.
pub fn hot_spots_table(spots: &[HotSpots], cell: f64, top: usize) -> String {
    let mut t = format!("false positives at the peak-F1 threshold, by {cell} m cell\n");
    for h in spots {
        t += &format!(
            "radius {} m, {}: threshold {:.3}, {} accepted, {} false positives in {} cells\n",
            h.radius,
            h.class,
            h.threshold,
            h.accepted,
            h.false_positives,
            h.cells.len()
        );
        if !h.cells.is_empty() {
            t += &format!("  {:>7} {:>7} {:>6} {:>7} {:>7}\n", "x", "y", "FPs", "frames", "score");
        }
        for c in h.cells.iter().take(top) {
            t += &format!("  {:>7.2} {:>7.2} {:>6} {:>7} {:>7.3}\n", c.x, c.y, c.false_positives, c.frames, c.mean_score);
        }
    }
    t
}

/// A metric as a percentage with one decimal, `-` where undefined.
fn percent(v: Option<f64>) -> String {
    v.map_or_else(|| "-".to_string(), |v| format!("{:.1}", 100.0 * v))
}

impl EvalReport {
    /// Detections on labelled frames, which were scored.
    pub fn scored_detections(&self) -> usize {
        self.detections.len()
    }

    /// Where the false positives are: for every radius and every scope with labels, the
    /// detections accepted at the peak-F1 threshold that matched no label, counted in a grid
    /// of `cell`-metre squares. Static clutter that the model takes for people shows up as a
    /// few cells holding most of them (what `--region`, `--static-scene` or training data
    /// with such objects address). Error: a cell size that is not a positive number.
    pub fn hot_spots(&self, cell: f64) -> Result<Vec<HotSpots>> {
        if !(cell.is_finite() && cell > 0.0) {
            return Err(Error::Invalid(format!("hot-spot cell size {cell} (need a positive number of metres)")));
        }
        let mut out = Vec::new();
        for r in &self.radii {
            for s in &r.scopes {
                let Some(last) = s.curve.peak_f1_step() else { continue };
                // Per cell: count, frames, score sum.
                let mut cells: HashMap<(i64, i64), (usize, Vec<usize>, f64)> = HashMap::new();
                for step in (0..=last).filter(|&i| !s.curve.true_positive[i]) {
                    let (frame, x, y) = self.detections[s.curve.accepted[step]];
                    let entry = cells.entry(((x / cell).round() as i64, (y / cell).round() as i64)).or_default();
                    entry.0 += 1;
                    entry.1.push(frame);
                    entry.2 += s.curve.threshold[step];
                }
                let false_positives = cells.values().map(|c| c.0).sum();
                let mut cells: Vec<((i64, i64), HotSpot)> = cells
                    .into_iter()
                    .map(|((i, j), (n, mut frames, score_sum))| {
                        frames.sort_unstable();
                        frames.dedup();
                        let spot = HotSpot { x: i as f64 * cell, y: j as f64 * cell, false_positives: n, frames: frames.len(), mean_score: score_sum / n as f64 };
                        ((i, j), spot)
                    })
                    .collect();
                cells.sort_by(|(ka, a), (kb, b)| b.false_positives.cmp(&a.false_positives).then((ka.1, ka.0).cmp(&(kb.1, kb.0))));
                out.push(HotSpots {
                    radius: r.radius,
                    class: s.scope.name(),
                    threshold: s.curve.threshold[last],
                    accepted: last + 1,
                    false_positives,
                    cells: cells.into_iter().map(|(_, spot)| spot).collect(),
                });
            }
        }
        Ok(out)
    }

    /// Each foreground class's score threshold at its peak F1 at `radius` (`None` where the
    /// class has no labels or nothing matched), and the peak F1.
    pub fn peak_f1_thresholds(&self, radius: f64) -> Vec<(Class, Option<(f64, f64)>)> {
        let Some(r) = self.radii.iter().find(|r| r.radius == radius) else { return Vec::new() };
        r.scopes
            .iter()
            .filter_map(|s| match s.scope {
                Scope::Class(c) => Some((c, s.curve.peak_f1_step().zip(s.curve.peak_f1()).map(|(step, f1)| (s.curve.threshold[step], f1)))),
                Scope::Agnostic => None,
            })
            .collect()
    }

    /// The human-readable table: per radius, one row per scope with the number of labels,
    /// AUC, peak-F1 and EER in percent.
    pub fn table(&self) -> String {
        let mut t = format!(
            "{} labelled frames, {} detections scored, {} on unlabelled frames ignored\n",
            self.labelled_frames, self.scored_detections(), self.ignored_detections
        );
        for r in &self.radii {
            t += &format!("radius {} m\n{:<12} {:>7} {:>7} {:>8} {:>7}\n", r.radius, "class", "labels", "AUC", "peak-F1", "EER");
            for s in &r.scopes {
                t += &format!(
                    "{:<12} {:>7} {:>7} {:>8} {:>7}\n",
                    s.scope.name(),
                    s.curve.n_labels,
                    percent(s.metrics.auc),
                    percent(s.metrics.peak_f1),
                    percent(s.metrics.eer)
                );
            }
        }
        t
    }

    /// Every curve point as CSV: `radius,class,rank,threshold,recall,precision`
    /// (rank 1 = the highest-scored detection). Classes without labels have no curve and
    /// no rows.
    pub fn write_csv(&self, mut w: impl Write) -> std::io::Result<()> {
        writeln!(w, "radius,class,rank,threshold,recall,precision")?;
        for r in &self.radii {
            for s in r.scopes.iter().filter(|s| s.curve.n_labels > 0) {
                let c = &s.curve;
                for i in 0..c.threshold.len() {
                    writeln!(w, "{},{},{},{},{},{}", r.radius, s.scope.name(), i + 1, c.threshold[i], c.recall[i], c.precision[i])?;
                }
            }
        }
        w.flush()
    }

    /// The machine-readable summary (metrics as fractions, `null` where undefined):
    /// `{"labelled_frames", "scored_detections", "ignored_detections",
    ///   "results": [{"radius", "classes": {NAME: {"labels", "auc", "peak_f1", "eer"}}}]}`.
    pub fn to_json(&self) -> serde_json::Value {
        let results: Vec<serde_json::Value> = self
            .radii
            .iter()
            .map(|r| {
                let classes: serde_json::Map<String, serde_json::Value> = r
                    .scopes
                    .iter()
                    .map(|s| {
                        let m = s.metrics;
                        let v = serde_json::json!({"labels": s.curve.n_labels, "auc": m.auc, "peak_f1": m.peak_f1, "eer": m.eer});
                        (s.scope.name().to_string(), v)
                    })
                    .collect();
                serde_json::json!({"radius": r.radius, "classes": classes})
            })
            .collect();
        serde_json::json!({
            "labelled_frames": self.labelled_frames,
            "scored_detections": self.scored_detections(),
            "ignored_detections": self.ignored_detections,
            "results": results,
        })
    }
}

#[cfg(test)]
mod tests {
    use crate::dataset::FrameLabels;
    use crate::sensor::SensorProfile;
    use std::collections::BTreeMap;
    use super::*;

    fn sequence(name: &str) -> Sequence {
        let scans = (0..4).map(|seq| crate::dataset::Scan { seq, time: seq as f64, ranges: vec![1.0; 3] }).collect();
        let mut labels = BTreeMap::new();
        labels.insert(1, FrameLabels { persons: vec![(2.0, 0.0)], walkers: vec![(3.0, 0.5)], ..Default::default() });
        labels.insert(2, FrameLabels::default());
        let mut sensor = SensorProfile::drow_s300();
        sensor.n_beams = 3;
        Sequence { name: name.into(), prefix: name.into(), sensor, scans, labels, odom: None }
    }

    fn det(sequence: &str, seq: u64, (r, phi): (f64, f64), probs: [f64; 4]) -> Detection {
        let (x, y) = rphi_to_xy(r, phi);
        Detection { sequence: sequence.into(), seq, x, y, probs, votes: None }
    }

    #[test]
    fn region_drops_what_lies_outside_it() {
        assert!(Region::parse("1,2,3").is_err() && Region::parse("2,1,0,1").is_err() && Region::parse("0,1,0,nan").is_err());
        let region = Region::parse("-1, 1, 1.5, 2.5").unwrap();
        let mut seqs = [sequence("a")];
        let mut dets = vec![
            det("a", 1, (2.0, 0.0), [0.1, 0.0, 0.1, 0.8]), // the person, inside
            det("a", 1, (3.0, 0.5), [0.3, 0.0, 0.6, 0.1]), // the walker, outside
            det("a", 1, (2.0, 1.2), [0.3, 0.0, 0.0, 0.7]), // a static object off to the side
        ];
        let before = evaluate(&seqs, &dets, &[0.5]).unwrap();
        assert_eq!(region.restrict(&mut seqs, &mut dets), (1, 2));
        assert_eq!(seqs[0].labels[&1].walkers, vec![]);
        let after = evaluate(&seqs, &dets, &[0.5]).unwrap();
        let person = |r: &EvalReport| r.radii[0].scopes[2].curve.precision.clone();
        assert_eq!(person(&before), vec![1.0, 0.5, 1.0 / 3.0]);
        assert_eq!(person(&after), vec![1.0]);
    }

    #[test]
    fn classes_agnostic_empty_and_unlabelled_frames() {
        let seqs = [sequence("a")];
        let dets = [
            det("a", 1, (2.0, 0.0), [0.1, 0.0, 0.1, 0.8]),  // the person
            det("a", 1, (3.0, 0.5), [0.3, 0.0, 0.6, 0.1]),  // the walker
            det("a", 2, (1.0, 0.0), [0.5, 0.0, 0.0, 0.5]),  // on a labelled empty frame: FP
            det("a", 3, (1.0, 0.0), [0.0, 0.0, 0.0, 1.0]),  // unlabelled frame: ignored
        ];
        let rep = evaluate(&seqs, &dets, &[0.5, 0.3]).unwrap();
        assert_eq!((rep.labelled_frames, rep.scored_detections(), rep.ignored_detections), (2, 3, 1));
        let person = &rep.radii[0].scopes[2];
        assert_eq!(person.scope, Scope::Class(Class::Person));
        assert_eq!(person.curve.n_labels, 1);
        // Scores 0.8 (TP), 0.5 (FP on the empty frame), 0.1 (the walker, FP as a person).
        assert_eq!(person.curve.precision, vec![1.0, 0.5, 1.0 / 3.0]);
        let agnostic = &rep.radii[0].scopes[3];
        assert_eq!(agnostic.curve.n_labels, 2);
        assert_eq!(agnostic.curve.recall, vec![0.5, 1.0, 1.0]);
        let wheelchair = &rep.radii[0].scopes[0];
        assert_eq!(wheelchair.metrics, Metrics::default(), "no wheelchair labels: undefined");
        let table = rep.table();
        assert!(table.contains("radius 0.3 m") && table.lines().any(|l| l.starts_with("wheelchair") && l.contains('-')), "{table}");
        let json = rep.to_json();
        assert_eq!(json["results"][0]["classes"]["person"]["peak_f1"], 1.0);
        assert!(json["results"][1]["classes"]["wheelchair"]["auc"].is_null());
        let mut csv = Vec::new();
        rep.write_csv(&mut csv).unwrap();
        let csv = String::from_utf8(csv).unwrap();
        assert_eq!(csv.lines().count(), 1 + 2 * 3 * 3, "no rows for the class without labels");
        assert!(csv.contains("0.5,person,1,0.8,1,1\n"), "{csv}");
    }

    #[test]
    fn hot_spots_count_the_false_positives_at_the_operating_point_per_cell() {
        let seqs = [sequence("a")];
        let dets = [
            det("a", 1, (1.0, 0.0), [0.0, 0.0, 0.05, 0.95]), // furniture at (0, 1), twice
            det("a", 2, (1.02, 0.01), [0.0, 0.0, 0.05, 0.95]),
            det("a", 1, (2.0, 0.0), [0.1, 0.0, 0.0, 0.9]), // the person
            det("a", 1, (5.0, 0.0), [0.9, 0.0, 0.0, 0.1]), // below the operating point
        ];
        let rep = evaluate(&seqs, &dets, &[0.5]).unwrap();
        let spots = rep.hot_spots(0.5).unwrap();
        let person = spots.iter().find(|h| h.class == "person").unwrap();
        // Peak F1 (0.5) is reached when the person is accepted, after both furniture hits.
        assert_eq!((person.threshold, person.accepted, person.false_positives), (0.9, 3, 2));
        assert_eq!(person.cells, vec![HotSpot { x: 0.0, y: 1.0, false_positives: 2, frames: 2, mean_score: 0.95 }]);
        assert!(spots.iter().all(|h| h.class != "wheelchair"), "no labels, no operating point");
        let table = hot_spots_table(&spots, 0.5, 5);
        assert!(table.contains("person: threshold 0.900, 3 accepted, 2 false positives in 1 cells"), "{table}");
        assert!(rep.hot_spots(0.0).unwrap_err().to_string().contains("cell size"));
    }

    #[test]
    fn bad_detections_are_named() {
        let seqs = [sequence("a")];
        let e = evaluate(&seqs, &[det("b", 1, (1.0, 0.0), [1.0, 0.0, 0.0, 0.0])], &[0.5]).unwrap_err().to_string();
        assert!(e.contains("detection 1") && e.contains("'b'") && e.contains("sequences: a"), "{e}");
        let e = evaluate(&seqs, &[det("a", 99, (1.0, 0.0), [1.0, 0.0, 0.0, 0.0])], &[0.5]).unwrap_err().to_string();
        assert!(e.contains("seq 99"), "{e}");
        let e = evaluate(&seqs, &[], &[-0.5]).unwrap_err().to_string();
        assert!(e.contains("radius"), "{e}");
        let e = evaluate(&[sequence("a"), sequence("a")], &[], &[0.5]).unwrap_err().to_string();
        assert!(e.contains("two sequences"), "{e}");
    }
}
