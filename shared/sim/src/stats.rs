//! Dataset statistics in the manner of the paper's Table I: sequences, scans, labelled scans
//! and, per class, the annotations and their distance histogram (1 m bins to 15 m); and the
//! scans' texture (noise, depth edges, mixed pixels, no-returns), measured the same way on
//! real recordings and on simulated ones, to calibrate a sensor profile's noise model.

use drow_core::dataset::{split_of, Class, Sequence};
use drow_core::sensor::is_no_return;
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

/// What the scanner's noise model shapes, measured on the scans themselves.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ScanTexture {
    /// Scans measured.
    pub scans: usize,
    /// Median |r[i-1] - 2 r[i] + r[i+1]| (m) over runs of three returns on one smooth surface
    /// within 5 m: about 1.65 sigma of the within-scan range noise on flat surfaces.
    pub roughness_m: f64,
    /// Neighbouring returns more than 0.15 m apart in range, per scan.
    pub edges_per_scan: f64,
    /// Returns between two neighbours more than 0.3 m apart, at least 0.1 m from both (the
    /// signature of a mixed pixel), per scan.
    pub mid_edge_per_scan: f64,
    /// Share of beams without a return.
    pub no_return: f64,
}

/// Texture of the scans of `seqs`.
pub fn scan_texture(seqs: &[Sequence]) -> ScanTexture {
    let (mut second, mut edges, mut mids, mut missing, mut beams, mut scans) = (Vec::new(), 0usize, 0usize, 0usize, 0usize, 0usize);
    for seq in seqs {
        for scan in &seq.scans {
            let r: Vec<Option<f64>> = scan.ranges.iter().map(|&x| (!is_no_return(x)).then_some(x as f64)).collect();
            scans += 1;
            beams += r.len();
            missing += r.iter().filter(|x| x.is_none()).count();
            for w in r.windows(2) {
                if let [Some(a), Some(b)] = w {
                    edges += usize::from((a - b).abs() > 0.15);
                }
            }
            for w in r.windows(3) {
                let [Some(a), Some(b), Some(c)] = w else { continue };
                let (lo, hi) = (a.min(*c), a.max(*c));
                if hi - lo > 0.3 && *b > lo + 0.1 && *b < hi - 0.1 {
                    mids += 1;
                }
                if *b < 5.0 && (a - b).abs() < 0.05 && (b - c).abs() < 0.05 {
                    second.push((a - 2.0 * b + c).abs());
                }
            }
        }
    }
    second.sort_by(f64::total_cmp);
    let per_scan = |n: usize| if scans > 0 { n as f64 / scans as f64 } else { 0.0 };
    ScanTexture {
        scans,
        roughness_m: second.get(second.len() / 2).copied().unwrap_or(0.0),
        edges_per_scan: per_scan(edges),
        mid_edge_per_scan: per_scan(mids),
        no_return: if beams > 0 { missing as f64 / beams as f64 } else { 0.0 },
    }
}

/// The texture as one line of text.
pub fn format_texture(t: &ScanTexture) -> String {
    format!(
        "scan texture ({} scans): roughness {:.1} mm (median 2nd difference), {:.1} depth edges/scan, {:.2} mid-edge returns/scan, {:.1}% no return\n",
        t.scans,
        1000.0 * t.roughness_m,
        t.edges_per_scan,
        t.mid_edge_per_scan,
        100.0 * t.no_return
    )
}

#[cfg(test)]
mod tests {
    use drow_core::dataset::{FrameLabels, Scan};
    use drow_core::sensor::SensorProfile;
    use std::collections::BTreeMap;
    use super::*;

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

    #[test]
    fn texture_counts_noise_edges_and_mixed_pixels() {
        let mut s = seq("a", vec![]);
        // A flat surface at 2 m with +-2 mm zig-zag, an edge to 4 m with one mid-edge return, a no-return.
        let mut ranges: Vec<f32> = (0..10).map(|i| 2.0 + if i % 2 == 0 { 0.002 } else { -0.002 }).collect();
        ranges.extend([3.0, 4.0, 4.0, drow_core::sensor::NO_RETURN]);
        s.scans = vec![Scan { seq: 0, time: 0.0, ranges }];
        let t = scan_texture(&[s]);
        assert_eq!(t.scans, 1);
        assert!((t.roughness_m - 0.008).abs() < 1e-5, "{t:?}");
        assert_eq!(t.edges_per_scan, 2.0);
        assert_eq!(t.mid_edge_per_scan, 1.0);
        assert!((t.no_return - 1.0 / 14.0).abs() < 1e-12);
        assert!(format_texture(&t).contains("8.0 mm"));
    }
}
