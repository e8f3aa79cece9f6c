//! Dataset statistics in the manner of the paper's Table I: sequences, scans, labelled scans
//! and, per class, the annotations and their distance histogram (1 m bins to 15 m).

use crate::dataset::{split_of, Class, Sequence};
use std::fmt::Write as _;

/// Number of 1 m distance bins; one more bin collects everything farther.
pub const DISTANCE_BINS: usize = 15;

/// Annotations of one class.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ClassStats {
    /// Annotations.
    pub count: u64,
    /// Annotations per 1 m of range; the last entry counts those at 15 m or more.
    pub histogram: [u64; DISTANCE_BINS + 1],
}

/// Statistics of one split (or of all sequences).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SplitStats {
    /// `train`, `val`, `test`, `all` or `total`.
    pub name: String,
    /// Sequences.
    pub sequences: usize,
    /// Scans.
    pub scans: usize,
    /// Labelled scans.
    pub labelled: usize,
    /// Per foreground class, in [`Class::FOREGROUND`] order.
    pub classes: [ClassStats; 3],
}

impl SplitStats {
    fn add(&mut self, seq: &Sequence) {
        self.sequences += 1;
        self.scans += seq.scans.len();
        self.labelled += seq.labels.len();
        for labels in seq.labels.values() {
            for (k, class) in Class::FOREGROUND.iter().enumerate() {
                for &(r, _) in labels.of(*class) {
                    let c = &mut self.classes[k];
                    c.count += 1;
                    c.histogram[(r.max(0.0).floor() as usize).min(DISTANCE_BINS)] += 1;
                }
            }
        }
    }

    fn merge(&mut self, other: &SplitStats) {
        self.sequences += other.sequences;
        self.scans += other.scans;
        self.labelled += other.labelled;
        for (a, b) in self.classes.iter_mut().zip(&other.classes) {
            a.count += b.count;
            for (x, y) in a.histogram.iter_mut().zip(&b.histogram) {
                *x += y;
            }
        }
    }
}

/// Statistics per split (`train`, `val`, `test` from the parent folder, else `all`), then a
/// `total` row when there is more than one group.
pub fn dataset_stats(seqs: &[Sequence]) -> Vec<SplitStats> {
    let mut groups: Vec<SplitStats> = Vec::new();
    for name in ["train", "val", "test", "all"] {
        let mut g = SplitStats { name: name.into(), ..Default::default() };
        for s in seqs.iter().filter(|s| split_of(&s.prefix).unwrap_or("all") == name) {
            g.add(s);
        }
        if g.sequences > 0 {
            groups.push(g);
        }
    }
    if groups.len() > 1 {
        let mut total = SplitStats { name: "total".into(), ..Default::default() };
        for g in &groups {
            total.merge(g);
        }
        groups.push(total);
    }
    groups
}

/// The table as text: one row per split, then the distance histograms of the last row.
pub fn format_table(stats: &[SplitStats]) -> String {
    let mut s = String::new();
    writeln!(s, "{:<8} {:>9} {:>9} {:>9} {:>12} {:>9} {:>9}", "split", "sequences", "scans", "labelled", "wheelchairs", "walkers", "persons").unwrap();
    for g in stats {
        writeln!(
            s,
            "{:<8} {:>9} {:>9} {:>9} {:>12} {:>9} {:>9}",
            g.name, g.sequences, g.scans, g.labelled, g.classes[0].count, g.classes[1].count, g.classes[2].count
        )
        .unwrap();
    }
    let Some(all) = stats.last() else { return s };
    writeln!(s, "\nannotations by distance ({}; 1 m bins)", all.name).unwrap();
    write!(s, "{:<11}", "class").unwrap();
    for b in 0..DISTANCE_BINS {
        write!(s, " {:>5}", format!("{b}-{}", b + 1)).unwrap();
    }
    writeln!(s, " {:>5}", format!("{DISTANCE_BINS}+")).unwrap();
    for (k, class) in Class::FOREGROUND.iter().enumerate() {
        write!(s, "{:<11}", class.name()).unwrap();
        for v in &all.classes[k].histogram {
            write!(s, " {v:>5}").unwrap();
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::{FrameLabels, Scan};
    use crate::sensor::SensorProfile;
    use std::collections::BTreeMap;

    fn seq(prefix: &str, persons: Vec<(f64, f64)>) -> Sequence {
        let mut labels = BTreeMap::new();
        labels.insert(0, FrameLabels { persons, walkers: vec![(0.5, 0.0)], ..Default::default() });
        let scans = vec![Scan { seq: 0, time: 0.0, ranges: vec![] }, Scan { seq: 1, time: 0.1, ranges: vec![] }];
        Sequence { name: prefix.into(), prefix: prefix.into(), sensor: SensorProfile::drow_s300(), scans, labels, odom: None }
    }

    #[test]
    fn counts_and_histograms_per_split() {
        let seqs = vec![seq("d/train/a", vec![(1.5, 0.0), (20.0, 0.0)]), seq("d/test/b", vec![(14.9, 0.1)])];
        let st = dataset_stats(&seqs);
        assert_eq!(st.iter().map(|g| g.name.as_str()).collect::<Vec<_>>(), vec!["train", "test", "total"]);
        let total = st.last().unwrap();
        assert_eq!((total.sequences, total.scans, total.labelled), (2, 4, 2));
        assert_eq!(total.classes[2].count, 3);
        assert_eq!(total.classes[2].histogram[1], 1);
        assert_eq!(total.classes[2].histogram[14], 1);
        assert_eq!(total.classes[2].histogram[15], 1);
        assert_eq!(total.classes[1].histogram[0], 2);
        let text = format_table(&st);
        assert!(text.contains("total") && text.contains("14-15") && text.contains("15+"), "{text}");
    }
}
