//! Training shards: the Rust preprocessing the trainer reads, so that training and serving
//! use the one implementation of cutouts and vote targets (train/serve parity by construction).
//!
//! Layout of `SHARDS/`: `manifest.json` (format `drow-shards/1`: the cutout parameters, classes,
//! shards, class counts, sources) and per shard `NAME.cutouts.npy` float32 `(M, T, samples)`,
//! `NAME.classes.npy` int64 `(M,)`, `NAME.offsets.npy` float32 `(M, 2)` (window-frame target
//! offset, zero for background). Samples come from the labelled frames: every foreground beam,
//! and every background beam or `negatives_per_frame` of them drawn at random (seeded). With
//! `hard_negative_fraction` > 0 that share of the drawn background comes from leg-sized blobs
//! (see [`leg_sized_blobs`]): the chair legs, posts and stands a detector confuses with legs,
//! which uniform draws pick only in proportion to the beams they cover.
//!
//! [`export_scans`] writes the other layout, whole scans for DR-SPAAM (format
//! `drow-scan-shards/1`, a [`ScanManifest`]): per labelled frame the `T = 1` cutouts of every
//! beam of it and its predecessors, `(M, history, N, samples)`, with classes `(M, N)` and
//! offsets `(M, N, 2)` of all its beams.

use crate::npy;
use drow_core::cutout::{CutoutBuilder, CutoutParams, Odometry};
use drow_core::dataset::{split_of, Class, Sequence};
use drow_core::error::{Error, Result};
use drow_core::sensor::{is_no_return, SensorProfile};
use drow_core::targets::vote_targets;
use rand::SeedableRng;
use rand::seq::index::sample;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Format tag of the manifest.
pub const FORMAT: &str = "drow-shards/1";

/// Format tag of the whole-scan manifest ([`export_scans`]).
pub const SCAN_FORMAT: &str = "drow-scan-shards/1";

/// What to export.
#[derive(Clone, Debug)]
pub struct ExportOptions {
    pub cutout: CutoutParams,
    /// Background beams per labelled frame (`None`: all of them).
    pub negatives_per_frame: Option<usize>,
    /// Share of the drawn background taken from leg-sized blobs (0: uniform draws only).
    pub hard_negative_fraction: f64,
    /// Times each hard negative drawn from a sequence's given hard beams ([`Background::hard`])
    /// is written (>= 1): uniform batches would otherwise show the few beams a model still gets
    /// wrong less than once per epoch.
    pub given_hard_copies: usize,
    pub seed: u64,
    /// Samples per shard file (the last shard of a group is smaller).
    pub shard_size: usize,
}

impl ExportOptions {
    /// Checks the cutout parameters and the hard-negative share, before any work is done.
    pub fn validate(&self) -> Result<()> {
        self.cutout.validate()?;
        if !(0.0..=1.0).contains(&self.hard_negative_fraction) {
            return Err(Error::Invalid(format!("hard-negative fraction {} is not in [0, 1]", self.hard_negative_fraction)));
        }
        if self.given_hard_copies == 0 {
            return Err(Error::Invalid("copies of each given hard negative: at least 1".into()));
        }
        Ok(())
    }
}

/// One shard's entry in the manifest.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ShardEntry {
    pub name: String,
    pub cutouts: String,
    pub classes: String,
    pub offsets: String,
    /// Samples: cutouts, or labelled frames of the scan layout.
    pub count: usize,
    /// Beams per scan (N) of the scan layout ([`ScanManifest`]); absent in the beam layout.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub beams: Option<usize>,
    pub profile: String,
    pub split: Option<String>,
}

/// One source sequence's entry in the manifest.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SourceEntry {
    pub sequence: String,
    pub profile: String,
    pub split: Option<String>,
    pub frames: usize,
}

/// `manifest.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Manifest {
    pub format: String,
    pub cutout: CutoutParams,
    pub classes: Vec<String>,
    pub shards: Vec<ShardEntry>,
    pub class_counts: [usize; 4],
    /// Background samples drawn as hard negatives, each copy of a given hard beam counted
    /// (uniform draws that hit a blob not counted; absent in older manifests).
    #[serde(default)]
    pub hard_negatives: usize,
    pub sources: Vec<SourceEntry>,
}

/// `manifest.json` of a whole-scan export (format [`SCAN_FORMAT`]).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ScanManifest {
    pub format: String,
    /// The `T = 1` cutout parameters of every scan.
    pub cutout: CutoutParams,
    /// Scans per sample, oldest first, the labelled one last.
    pub scan_history: usize,
    pub classes: Vec<String>,
    pub shards: Vec<ShardEntry>,
    /// Over all beams of the labelled frames.
    pub class_counts: [usize; 4],
    pub sources: Vec<SourceEntry>,
}

/// Widest blob (m) that counts as leg-sized: a leg, a post, a chair leg; not a person's pair.
const BLOB_MAX_WIDTH_M: f64 = 0.3;
/// Range step (m) that separates two blobs, and by which a blob stands in front of its neighbours.
const BLOB_JUMP_M: f32 = 0.1;

/// Marks the beams on leg-sized blobs: runs of returns without a range step of
/// [`BLOB_JUMP_M`], at most [`BLOB_MAX_WIDTH_M`] from end to end, that stand in front of the
/// beams on either side (or of the scan's edge or a no-return).
pub fn leg_sized_blobs(sensor: &SensorProfile, ranges: &[f32]) -> Vec<bool> {
    let n = ranges.len();
    let mut out = vec![false; n];
    let mut start = 0;
    while start < n {
        if is_no_return(ranges[start]) {
            start += 1;
            continue;
        }
        let mut end = start;
        while end + 1 < n && !is_no_return(ranges[end + 1]) && (ranges[end + 1] - ranges[end]).abs() < BLOB_JUMP_M {
            end += 1;
        }
        let near = ranges[start..=end].iter().copied().fold(f32::INFINITY, f32::min);
        let behind = |j: Option<usize>| j.is_none_or(|j| is_no_return(ranges[j]) || ranges[j] > near + BLOB_JUMP_M);
        let xy = |i: usize| drow_core::geometry::rphi_to_xy(ranges[i] as f64, sensor.beam_angle(i));
        let (a, b) = (xy(start), xy(end));
        let width = (a.0 - b.0).hypot(a.1 - b.1);
        if width <= BLOB_MAX_WIDTH_M && behind(start.checked_sub(1)) && behind(Some(end + 1).filter(|&j| j < n)) {
            out[start..=end].iter_mut().for_each(|o| *o = true);
        }
        start = end + 1;
    }
    out
}

/// The samples that share shard files: one split and sensor profile (and, for whole scans,
/// one beam count).
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
struct Group {
    split: Option<String>,
    profile: String,
    /// Beams per sample: `None` in the single-beam layout (one class per sample), `Some(N)`
    /// for whole scans (N classes per sample).
    beams: Option<usize>,
}

/// Samples of one group waiting to fill a shard.
#[derive(Default)]
struct Pending {
    count: usize,
    cutouts: Vec<f32>,
    classes: Vec<i64>,
    offsets: Vec<f32>,
}

/// A shard on disk.
struct Written {
    name: String,
    /// The cutouts, classes and offsets files.
    files: [String; 3],
    count: usize,
    group: Group,
}

/// Buffers samples per [`Group`] and writes a shard whenever one holds `shard_size`.
///
/// A sample's cutouts are `(steps, samples)` in the single-beam layout and
/// `(steps, N, samples)` for whole scans, so a shard holds cutouts `(M, steps[, N], samples)`,
/// classes `(M[, N])` and offsets `(M[, N], 2)`.
struct Writer<'a> {
    dir: &'a Path,
    /// Scans per sample: `T` of the cutouts, or the scan history.
    steps: usize,
    samples: usize,
    shard_size: usize,
    pending: BTreeMap<Group, Pending>,
    shards: Vec<Written>,
}

impl<'a> Writer<'a> {
    /// Checks `shard_size` and creates `dir`.
    fn new(dir: &'a Path, steps: usize, samples: usize, shard_size: usize) -> Result<Self> {
        if shard_size == 0 {
            return Err(Error::Invalid("shard size must be at least 1".into()));
        }
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        Ok(Writer { dir, steps, samples, shard_size, pending: BTreeMap::new(), shards: Vec::new() })
    }

    /// Shape of one sample's cutouts in `group`'s shards.
    fn sample_shape(&self, group: &Group) -> Vec<usize> {
        match group.beams {
            None => vec![self.steps, self.samples],
            Some(n) => vec![self.steps, n, self.samples],
        }
    }

    fn write(&mut self, group: &Group, p: Pending) -> Result<()> {
        if p.count == 0 {
            return Ok(());
        }
        let name = format!("shard-{:05}", self.shards.len());
        let files = [format!("{name}.cutouts.npy"), format!("{name}.classes.npy"), format!("{name}.offsets.npy")];
        let shape = |tail: &[usize]| [&[p.count], group.beams.as_slice(), tail].concat();
        npy::write(self.dir.join(&files[0]), &[&[p.count][..], &self.sample_shape(group)].concat(), &p.cutouts)?;
        npy::write(self.dir.join(&files[1]), &shape(&[]), &p.classes)?;
        npy::write(self.dir.join(&files[2]), &shape(&[2]), &p.offsets)?;
        self.shards.push(Written { name, files, count: p.count, group: group.clone() });
        Ok(())
    }

    /// Adds one sample: its cutouts and its one (or, for whole scans, N) classes and offsets.
    fn push(&mut self, group: &Group, cutouts: &[f32], classes: &[Class], offsets: &[[f32; 2]]) -> Result<()> {
        debug_assert_eq!(cutouts.len(), self.sample_shape(group).iter().product::<usize>());
        debug_assert!(classes.len() == group.beams.unwrap_or(1) && offsets.len() == classes.len());
        if !self.pending.contains_key(group) {
            self.pending.insert(group.clone(), Pending::default());
        }
        let p = self.pending.get_mut(group).expect("inserted above");
        p.count += 1;
        p.cutouts.extend_from_slice(cutouts);
        p.classes.extend(classes.iter().map(|&c| c as i64));
        p.offsets.extend(offsets.iter().flatten());
        if p.count >= self.shard_size {
            let p = std::mem::take(p);
            self.write(group, p)?;
        }
        Ok(())
    }

    /// Writes what is left of every group (in group order); the shards, or the error of an
    /// export without a labelled frame.
    fn finish(mut self) -> Result<Vec<Written>> {
        for (group, p) in std::mem::take(&mut self.pending) {
            self.write(&group, p)?;
        }
        if self.shards.is_empty() {
            return Err(Error::Invalid("no labelled frame in the given data: nothing to export".into()));
        }
        Ok(self.shards)
    }

    /// [`Self::finish`], as the manifest's shard entries.
    fn entries(self) -> Result<Vec<ShardEntry>> {
        Ok(self
            .finish()?
            .into_iter()
            .map(|w| {
                let [cutouts, classes, offsets] = w.files;
                ShardEntry { name: w.name, cutouts, classes, offsets, count: w.count, beams: w.group.beams, profile: w.group.profile, split: w.group.split }
            })
            .collect())
    }
}

/// The cutout builder for `sensor`'s geometry, made on first use (one per beam count and field
/// of view).
fn builder_for<'b>(builders: &'b mut BTreeMap<(usize, u64), CutoutBuilder>, params: &CutoutParams, sensor: &SensorProfile) -> Result<&'b mut CutoutBuilder> {
    Ok(match builders.entry((sensor.n_beams, sensor.fov_deg.to_bits())) {
        std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
        std::collections::btree_map::Entry::Vacant(e) => e.insert(CutoutBuilder::new(params, sensor)?),
    })
}

/// The class names, in class-index order.
fn class_names() -> Vec<String> {
    Class::ALL.iter().map(|c| c.name().to_string()).collect()
}

/// Writes `manifest` to `out_dir/manifest.json` (pretty, with a trailing newline).
fn write_manifest(out_dir: &Path, manifest: &impl Serialize) -> Result<()> {
    let path = out_dir.join("manifest.json");
    let text = serde_json::to_string_pretty(manifest).expect("manifest serialises");
    std::fs::write(&path, text + "\n").map_err(|e| Error::io(&path, e))
}

/// Exports the labelled frames of `sequences` into `out_dir` and returns the manifest.
pub fn export(sequences: &[Sequence], opts: &ExportOptions, out_dir: &Path) -> Result<Manifest> {
    export_masked(sequences, &vec![Background::default(); sequences.len()], opts, out_dir)
}

/// A set of beams of each labelled frame (by row) of one sequence, e.g. `drow adapt`'s scenery
/// beams. A labelled row it does not hold has none.
pub type BackgroundMask = std::collections::BTreeMap<usize, Vec<bool>>;

/// Where one sequence's background samples may come from, for [`export_masked`].
#[derive(Clone, Copy, Debug, Default)]
pub struct Background<'a> {
    /// The beams that may be exported as background (`None`: every background beam).
    pub allowed: Option<&'a BackgroundMask>,
    /// Beams the hard negatives are drawn from first, before each frame's [`leg_sized_blobs`]
    /// fill the rest of their share: `drow adapt --hard-negative-score` passes the scenery beams
    /// a model still scores as foreground.
    pub hard: Option<&'a BackgroundMask>,
}

/// [`export`], with each sequence's background (`backgrounds` is aligned with `sequences`)
/// drawn from the beams its [`Background`] allows, and its hard negatives from its hard beams.
pub fn export_masked(sequences: &[Sequence], backgrounds: &[Background], opts: &ExportOptions, out_dir: &Path) -> Result<Manifest> {
    if backgrounds.len() != sequences.len() {
        return Err(Error::Invalid(format!("{} background masks for {} sequences", backgrounds.len(), sequences.len())));
    }
    opts.validate()?;
    let (t, s) = (opts.cutout.time_steps, opts.cutout.samples);
    let per_sample = t * s;
    let mut writer = Writer::new(out_dir, t, s, opts.shard_size)?;
    let mut counts = [0usize; 4];
    let mut hard_negatives = 0;
    let mut sources = Vec::new();
    let mut builders: BTreeMap<(usize, u64), CutoutBuilder> = BTreeMap::new();
    let mut frame = Vec::new();

    for (k, seq) in sequences.iter().enumerate() {
        let split = split_of(&seq.prefix).map(str::to_string);
        let group = Group { split: split.clone(), profile: seq.sensor.name.clone(), beams: None };
        let builder = builder_for(&mut builders, &opts.cutout, &seq.sensor)?;
        frame.resize(builder.output_len(), 0.0);
        let rows = seq.labelled_rows();
        for &row in &rows {
            let labels = seq.labels_at(row).expect("labelled row has labels");
            builder.sequence_row_into(seq, row, &mut frame)?;
            let targets = vote_targets(&seq.sensor, &seq.scans[row].ranges, labels)?;
            let allowed = backgrounds[k].allowed.map(|m| m.get(&row).map(Vec::as_slice).unwrap_or(&[]));
            let background: Vec<usize> = (0..seq.sensor.n_beams)
                .filter(|&i| targets.classes[i] == Class::Background && allowed.is_none_or(|a| a.get(i).copied().unwrap_or(false)))
                .collect();
            let mut chosen: Vec<usize> = (0..seq.sensor.n_beams).filter(|&i| targets.classes[i] != Class::Background).collect();
            match opts.negatives_per_frame {
                Some(n) if n < background.len() => {
                    // Seeded per (seed, sequence, row): the same data gives the same shards.
                    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(opts.seed ^ ((k as u64) << 32) ^ row as u64);
                    let mut pool = background;
                    let mut h = 0;
                    if opts.hard_negative_fraction > 0.0 {
                        // The given hard beams first (e.g. a model's own mistakes), then the
                        // leg-sized blobs fill the quota.
                        let mut quota = (opts.hard_negative_fraction * n as f64).round() as usize;
                        let given = backgrounds[k].hard.map(|m| m.get(&row).cloned().unwrap_or_default());
                        let blobs = leg_sized_blobs(&seq.sensor, &seq.scans[row].ranges);
                        let tiers = given.iter().map(|m| (m, opts.given_hard_copies)).chain(std::iter::once((&blobs, 1)));
                        for (tier, copies) in tiers {
                            let (hard, easy): (Vec<usize>, Vec<usize>) = pool.iter().partition(|&&i| tier.get(i).copied().unwrap_or(false));
                            let take = quota.min(hard.len());
                            let picked = sample(&mut rng, hard.len(), take).into_vec();
                            let mut taken = vec![false; hard.len()];
                            picked.iter().for_each(|&j| taken[j] = true);
                            chosen.extend(picked.iter().flat_map(|&j| std::iter::repeat_n(hard[j], copies)));
                            // What is left stays in the pool: the next tier's and the uniform draws'.
                            pool = easy.into_iter().chain(hard.iter().zip(&taken).filter(|(_, &t)| !t).map(|(&i, _)| i)).collect();
                            quota -= take;
                            h += take;
                            hard_negatives += take * copies;
                        }
                    }
                    chosen.extend(sample(&mut rng, pool.len(), n - h).into_iter().map(|j| pool[j]));
                }
                _ => chosen.extend_from_slice(&background),
            }
            chosen.sort_unstable();
            for i in chosen {
                let c = targets.classes[i];
                counts[c.index()] += 1;
                writer.push(&group, &frame[i * per_sample..(i + 1) * per_sample], &[c], &targets.offsets[i..=i])?;
            }
        }
        sources.push(SourceEntry { sequence: seq.name.clone(), profile: seq.sensor.name.clone(), split, frames: rows.len() });
    }
    let shards = writer.entries()?;
    let manifest = Manifest {
        format: FORMAT.into(),
        cutout: opts.cutout.clone(),
        classes: class_names(),
        shards,
        class_counts: counts,
        hard_negatives,
        sources,
    };
    write_manifest(out_dir, &manifest)?;
    Ok(manifest)
}

/// Exports whole scans for DR-SPAAM training into `out_dir` and returns the manifest (format
/// [`SCAN_FORMAT`]).
///
/// One sample per labelled row `r` of every sequence: the `T = 1` cutouts of every beam of rows
/// `r - history + 1 ..= r`, oldest first (rows before 0 repeat row 0), each cut from its own
/// scan alone, with the classes and vote offsets of all beams of row `r` (background included).
/// Per shard: `NAME.cutouts.npy` float32 `(M, history, N, samples)`, `NAME.classes.npy` int64
/// `(M, N)`, `NAME.offsets.npy` float32 `(M, N, 2)`; shards are grouped by split, sensor
/// profile and beam count.
pub fn export_scans(sequences: &[Sequence], cutout: &CutoutParams, history: usize, shard_size: usize, out_dir: &Path) -> Result<ScanManifest> {
    cutout.validate()?;
    let why = "the scan layout stacks each scan's own T=1 cutouts; the memory carries time";
    if cutout.time_steps != 1 {
        return Err(Error::Invalid(format!("cutout time_steps = {} (need 1: {why})", cutout.time_steps)));
    }
    match cutout.odometry {
        Odometry::None => {}
        Odometry::Rotation => return Err(Error::Invalid(format!("cutout odometry = rotation (need none: {why})"))),
    }
    if history == 0 {
        return Err(Error::Invalid("scan history must be at least 1".into()));
    }
    let mut writer = Writer::new(out_dir, history, cutout.samples, shard_size)?;
    let mut counts = [0usize; 4];
    let mut sources = Vec::new();
    let mut builders: BTreeMap<(usize, u64), CutoutBuilder> = BTreeMap::new();
    let mut sample = Vec::new();
    for seq in sequences {
        let split = split_of(&seq.prefix).map(str::to_string);
        let n = seq.sensor.n_beams;
        let group = Group { split: split.clone(), profile: seq.sensor.name.clone(), beams: Some(n) };
        let builder = builder_for(&mut builders, cutout, &seq.sensor)?;
        let per_scan = builder.output_len();
        // Each row's cutouts are cut once, however many histories hold it.
        let mut cut: BTreeMap<usize, Vec<f32>> = BTreeMap::new();
        let rows = seq.labelled_rows();
        for &row in &rows {
            let oldest = (row + 1).saturating_sub(history);
            cut.retain(|&r, _| r >= oldest);
            sample.clear();
            for k in 0..history {
                let r = (row + 1 + k).saturating_sub(history);
                if let std::collections::btree_map::Entry::Vacant(e) = cut.entry(r) {
                    let mut buf = vec![0.0; per_scan];
                    builder.sequence_row_into(seq, r, &mut buf)?;
                    e.insert(buf);
                }
                sample.extend_from_slice(&cut[&r]);
            }
            let labels = seq.labels_at(row).expect("labelled row has labels");
            let targets = vote_targets(&seq.sensor, &seq.scans[row].ranges, labels)?;
            targets.classes.iter().for_each(|c| counts[c.index()] += 1);
            writer.push(&group, &sample, &targets.classes, &targets.offsets)?;
        }
        sources.push(SourceEntry { sequence: seq.name.clone(), profile: seq.sensor.name.clone(), split, frames: rows.len() });
    }
    let shards = writer.entries()?;
    let manifest = ScanManifest {
        format: SCAN_FORMAT.into(),
        cutout: cutout.clone(),
        scan_history: history,
        classes: class_names(),
        shards,
        class_counts: counts,
        sources,
    };
    write_manifest(out_dir, &manifest)?;
    Ok(manifest)
}

#[cfg(test)]
mod tests {
    use drow_core::dataset::{FrameLabels, Scan};
    use drow_core::sensor::NO_RETURN;
    use super::*;

    fn sequence(dir: &Path) -> Sequence {
        let mut sensor = SensorProfile::drow_s300();
        sensor.n_beams = 60;
        sensor.fov_deg = 59.0;
        let scans = (0..4)
            .map(|k| Scan { seq: k, time: k as f64 * 0.08, ranges: (0..60).map(|i| 3.0 + (i % 5) as f32 * 0.1).collect() })
            .collect();
        let mut labels = BTreeMap::new();
        labels.insert(2, FrameLabels { persons: vec![(3.1, 0.0)], ..Default::default() });
        labels.insert(3, FrameLabels::default());
        Sequence { name: "s".into(), prefix: dir.join("train/s"), sensor, scans, labels, odom: None }
    }

    #[test]
    fn exports_all_foreground_and_sampled_background() {
        let dir = tempfile::tempdir().unwrap();
        let seq = sequence(dir.path());
        let opts = ExportOptions { cutout: CutoutParams { time_steps: 2, ..Default::default() }, negatives_per_frame: Some(5), hard_negative_fraction: 0.0, seed: 1, given_hard_copies: 1, shard_size: 8 };
        let m = export(std::slice::from_ref(&seq), &opts, &dir.path().join("out")).unwrap();
        let fg = vote_targets(&seq.sensor, &seq.scans[2].ranges, seq.labels_at(2).unwrap()).unwrap().foreground_count();
        assert!(fg > 0);
        assert_eq!(m.class_counts, [10, 0, 0, fg]);
        assert_eq!(m.shards.iter().map(|s| s.count).sum::<usize>(), 10 + fg);
        assert!(m.shards.iter().all(|s| s.count <= 8 && s.split.as_deref() == Some("train")));
        let a = npy::read(dir.path().join("out").join(&m.shards[0].cutouts)).unwrap();
        assert_eq!(a.shape, vec![m.shards[0].count, 2, 48]);
        let bad: Vec<f64> = a.data.iter().copied().filter(|v| v.abs() > 1.0 + 1e-5).collect();
        assert!(bad.is_empty(), "{:?}", &bad[..bad.len().min(5)]);
        // The same seed gives the same shards.
        let m2 = export(std::slice::from_ref(&seq), &opts, &dir.path().join("out2")).unwrap();
        let b = npy::read(dir.path().join("out2").join(&m2.shards[0].cutouts)).unwrap();
        assert_eq!(a.data, b.data);
        let text = std::fs::read_to_string(dir.path().join("out/manifest.json")).unwrap();
        assert!(text.contains("\"format\": \"drow-shards/1\"") && text.contains("\"time_steps\": 2"), "{text}");
    }

    #[test]
    fn a_background_mask_limits_the_negatives_to_its_beams() {
        let dir = tempfile::tempdir().unwrap();
        let seq = sequence(dir.path());
        let opts = ExportOptions { cutout: CutoutParams::default(), negatives_per_frame: None, hard_negative_fraction: 0.0, given_hard_copies: 1, seed: 0, shard_size: 1000 };
        // Row 2: beams 0-9 allowed; row 3 absent from the mask: no background at all.
        let mask: BackgroundMask = [(2, (0..60).map(|i| i < 10).collect())].into_iter().collect();
        let m = export_masked(std::slice::from_ref(&seq), &[Background { allowed: Some(&mask), hard: None }], &opts, &dir.path().join("out")).unwrap();
        let fg = vote_targets(&seq.sensor, &seq.scans[2].ranges, seq.labels_at(2).unwrap()).unwrap();
        let allowed_bg = (0..10).filter(|&i| fg.classes[i] == Class::Background).count();
        assert_eq!(m.class_counts, [allowed_bg, 0, 0, fg.foreground_count()]);
        let e = export_masked(std::slice::from_ref(&seq), &[], &opts, &dir.path().join("o2")).unwrap_err().to_string();
        assert!(e.contains("0 background masks for 1 sequences"), "{e}");
    }

    #[test]
    fn no_labelled_frames_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let mut seq = sequence(dir.path());
        seq.labels.clear();
        let opts = ExportOptions { cutout: CutoutParams::default(), negatives_per_frame: None, hard_negative_fraction: 0.0, given_hard_copies: 1, seed: 0, shard_size: 100 };
        let e = export(&[seq], &opts, &dir.path().join("o")).unwrap_err().to_string();
        assert!(e.contains("no labelled frame"), "{e}");
    }

    #[test]
    fn leg_sized_blobs_are_small_and_in_front() {
        let mut sensor = SensorProfile::drow_s300();
        sensor.n_beams = 40;
        sensor.fov_deg = 39.0; // 1 degree per beam: 5 cm between beams at 3 m
        let mut r = vec![3.0f32; 40];
        r[10..13].fill(2.0); // a 10 cm post in front of the wall
        r[25..35].fill(2.0); // a 35 cm box: too wide
        r[0] = NO_RETURN;
        r[1] = 2.5; // a lone return beside a no-return, in front of the wall
        r[38..40].fill(3.5); // a gap in the wall: behind, not in front
        let blobs = leg_sized_blobs(&sensor, &r);
        let marked: Vec<usize> = (0..40).filter(|&i| blobs[i]).collect();
        assert_eq!(marked, vec![1, 10, 11, 12]);
    }

    #[test]
    fn hard_negatives_come_from_blobs() {
        let dir = tempfile::tempdir().unwrap();
        let mut seq = sequence(dir.path());
        // A leg-sized post 2 m out at beams 40-41, far from the labelled person at beam ~30.
        for scan in &mut seq.scans {
            scan.ranges.fill(3.0);
            scan.ranges[40..42].fill(2.0);
        }
        let blobs = leg_sized_blobs(&seq.sensor, &seq.scans[2].ranges);
        assert!(blobs[40] && blobs[41] && blobs.iter().filter(|&&b| b).count() == 2);
        let cutout = CutoutParams::default();
        let uniform = ExportOptions { cutout: cutout.clone(), negatives_per_frame: Some(4), hard_negative_fraction: 0.0, given_hard_copies: 1, seed: 3, shard_size: 100 };
        let hard = ExportOptions { hard_negative_fraction: 0.5, ..uniform.clone() };
        let m = export(std::slice::from_ref(&seq), &hard, &dir.path().join("hard")).unwrap();
        // Two labelled frames, two of four negatives from the post in each.
        assert_eq!((m.hard_negatives, m.class_counts[0]), (4, 8));
        let m0 = export(std::slice::from_ref(&seq), &uniform, &dir.path().join("uniform")).unwrap();
        assert_eq!((m0.hard_negatives, m0.class_counts[0]), (0, 8));
        // Given hard beams come first: beams 50-51 of each labelled frame, a step in the wall no
        // blob rule marks, whose cutouts no other beam has; with one of them given, a blob of
        // the post fills the frame's second hard negative.
        let mut stepped = seq.clone();
        for scan in &mut stepped.scans {
            scan.ranges[50..52].copy_from_slice(&[3.3, 3.6]);
        }
        let cutouts = scan_cutouts(&stepped, 2);
        let of_beams = |beams: std::ops::Range<usize>, a: &npy::Array| a.data.chunks(48).filter(|c| beams.clone().any(|b| *c == &cutouts[b * 48..(b + 1) * 48])).count();
        let given = |beams: std::ops::Range<usize>| -> BackgroundMask { [2, 3].into_iter().map(|row| (row, (0..60).map(|i| beams.contains(&i)).collect())).collect() };
        // (Uniform draws may pick a post's beam as well: at least the quota's count is asserted.)
        for (beams, from_given, from_post) in [(50..52, 4, 0), (50..51, 2, 2)] {
            let out = dir.path().join(format!("given{}", beams.len()));
            let m = export_masked(std::slice::from_ref(&stepped), &[Background { allowed: None, hard: Some(&given(beams.clone())) }], &hard, &out).unwrap();
            assert_eq!((m.hard_negatives, m.class_counts[0]), (4, 8));
            let a = npy::read(out.join(&m.shards[0].cutouts)).unwrap();
            assert_eq!(of_beams(beams.clone(), &a), from_given, "given beams {beams:?}");
            assert!(of_beams(40..42, &a) >= from_post, "given beams {beams:?}");
        }
        // Copies: each given hard negative written three times, the blobs and uniform draws once.
        let copied = ExportOptions { given_hard_copies: 3, ..hard.clone() };
        let out = dir.path().join("copied");
        let m = export_masked(std::slice::from_ref(&stepped), &[Background { allowed: None, hard: Some(&given(50..51)) }], &copied, &out).unwrap();
        assert_eq!((m.hard_negatives, m.class_counts[0]), (2 * (3 + 1), 2 * (4 + 2)));
        let a = npy::read(out.join(&m.shards[0].cutouts)).unwrap();
        assert_eq!(of_beams(50..51, &a), 6);
        let e = export(std::slice::from_ref(&seq), &ExportOptions { given_hard_copies: 0, ..hard.clone() }, &dir.path().join("none")).unwrap_err().to_string();
        assert!(e.contains("copies of each given hard negative"), "{e}");
        let m = export(std::slice::from_ref(&stepped), &hard, &dir.path().join("blobs")).unwrap();
        let a = npy::read(dir.path().join("blobs").join(&m.shards[0].cutouts)).unwrap();
        assert!(of_beams(50..52, &a) < 4 && of_beams(40..42, &a) == 4, "without them, the post's blobs");
        let bad = ExportOptions { hard_negative_fraction: 1.5, ..uniform };
        let e = export(&[seq], &bad, &dir.path().join("bad")).unwrap_err().to_string();
        assert!(e.contains("hard-negative fraction 1.5"), "{e}");
    }

    /// The T=1 cutouts of every beam of `row`, from a builder of its own.
    fn scan_cutouts(seq: &Sequence, row: usize) -> Vec<f64> {
        drow_core::cutout::sequence_cutouts(seq, row, &CutoutParams::default()).unwrap().into_iter().map(f64::from).collect()
    }

    /// Different ranges in every scan, so that a history in the wrong order shows.
    fn moving_sequence(dir: &Path) -> Sequence {
        let mut seq = sequence(dir);
        for (k, scan) in seq.scans.iter_mut().enumerate() {
            scan.ranges.iter_mut().enumerate().for_each(|(i, r)| *r = 2.5 + ((i + 7 * k) % 9) as f32 * 0.15);
        }
        seq
    }

    #[test]
    fn scan_export_writes_whole_scans_and_their_manifest() {
        let dir = tempfile::tempdir().unwrap();
        let seq = moving_sequence(dir.path());
        let out = dir.path().join("out");
        let m = export_scans(std::slice::from_ref(&seq), &CutoutParams::default(), 3, 1, &out).unwrap();
        assert_eq!((m.format.as_str(), m.scan_history, m.cutout.time_steps), (SCAN_FORMAT, 3, 1));
        assert_eq!(m.classes, vec!["background", "wheelchair", "walker", "person"]);
        // Rows 2 and 3 are labelled; one frame per shard.
        assert_eq!(m.shards.len(), 2);
        assert!(m.shards.iter().all(|s| s.count == 1 && s.beams == Some(60) && s.split.as_deref() == Some("train") && s.profile == seq.sensor.name));
        assert_eq!((m.sources.len(), m.sources[0].frames), (1, 2));
        let mut want = [0usize; 4];
        for row in [2, 3] {
            vote_targets(&seq.sensor, &seq.scans[row].ranges, seq.labels_at(row).unwrap()).unwrap().classes.iter().for_each(|c| want[c.index()] += 1);
        }
        assert_eq!(m.class_counts, want);
        assert_eq!(m.class_counts.iter().sum::<usize>(), 2 * 60);
        let a = npy::read(out.join(&m.shards[0].cutouts)).unwrap();
        assert_eq!((a.shape, a.descr.as_str()), (vec![1, 3, 60, 48], "<f4"));
        let c = npy::read(out.join(&m.shards[0].classes)).unwrap();
        assert_eq!((c.shape, c.descr.as_str()), (vec![1, 60], "<i8"));
        let targets = vote_targets(&seq.sensor, &seq.scans[2].ranges, seq.labels_at(2).unwrap()).unwrap();
        assert_eq!(c.data, targets.classes.iter().map(|&k| k as i64 as f64).collect::<Vec<_>>());
        let o = npy::read(out.join(&m.shards[0].offsets)).unwrap();
        assert_eq!((o.shape, o.descr.as_str()), (vec![1, 60, 2], "<f4"));
        assert_eq!(o.data, targets.offsets.iter().flatten().map(|&v| v as f64).collect::<Vec<_>>());
        let text = std::fs::read_to_string(out.join("manifest.json")).unwrap();
        assert!(text.ends_with("}\n") && text.contains("\"format\": \"drow-scan-shards/1\"") && text.contains("\"scan_history\": 3"), "{text}");
        assert!(text.contains("\"beams\": 60"), "{text}");
        // Both frames in one shard with a larger shard size.
        let m = export_scans(std::slice::from_ref(&seq), &CutoutParams::default(), 3, 256, &dir.path().join("one")).unwrap();
        assert_eq!(m.shards.iter().map(|s| s.count).collect::<Vec<_>>(), vec![2]);
    }

    #[test]
    fn scan_history_is_oldest_first() {
        let dir = tempfile::tempdir().unwrap();
        let seq = moving_sequence(dir.path());
        let out = dir.path().join("out");
        let m = export_scans(std::slice::from_ref(&seq), &CutoutParams::default(), 3, 1, &out).unwrap();
        // Labelled row 2 with history 3: rows 0, 1, 2; then row 3: rows 1, 2, 3.
        let rows: Vec<Vec<f64>> = (0..4).map(|r| scan_cutouts(&seq, r)).collect();
        assert_ne!(rows[0], rows[1]);
        for (shard, newest) in m.shards.iter().zip([2, 3]) {
            let a = npy::read(out.join(&shard.cutouts)).unwrap();
            assert_eq!(a.data, [&rows[newest - 2][..], &rows[newest - 1], &rows[newest]].concat(), "row {newest}");
        }
    }

    #[test]
    fn scan_history_repeats_row_0_before_the_start() {
        let dir = tempfile::tempdir().unwrap();
        let seq = moving_sequence(dir.path());
        let out = dir.path().join("out");
        // Labelled row 2 with history 5: rows 0, 0, 0, 1, 2.
        let m = export_scans(std::slice::from_ref(&seq), &CutoutParams::default(), 5, 1, &out).unwrap();
        let a = npy::read(out.join(&m.shards[0].cutouts)).unwrap();
        assert_eq!(a.shape, vec![1, 5, 60, 48]);
        let r: Vec<Vec<f64>> = (0..3).map(|k| scan_cutouts(&seq, k)).collect();
        assert_eq!(a.data, [&r[0][..], &r[0], &r[0], &r[1], &r[2]].concat());
        // History 1: the labelled scan alone.
        let m = export_scans(std::slice::from_ref(&seq), &CutoutParams::default(), 1, 1, &dir.path().join("h1")).unwrap();
        assert_eq!(npy::read(dir.path().join("h1").join(&m.shards[0].cutouts)).unwrap().data, r[2]);
    }

    #[test]
    fn scan_export_refuses_temporal_cutouts_odometry_and_empty_settings() {
        let dir = tempfile::tempdir().unwrap();
        let seq = sequence(dir.path());
        let out = dir.path().join("out");
        let scans = |cutout: &CutoutParams, history, shard_size| export_scans(std::slice::from_ref(&seq), cutout, history, shard_size, &out).unwrap_err().to_string();
        let e = scans(&CutoutParams::temporal(5, Odometry::None), 5, 10);
        assert!(e.contains("time_steps = 5") && e.contains("the memory carries time"), "{e}");
        let e = scans(&CutoutParams::temporal(1, Odometry::Rotation), 5, 10);
        assert!(e.contains("odometry = rotation (need none") && e.contains("the memory carries time"), "{e}");
        let e = scans(&CutoutParams::default(), 0, 10);
        assert!(e.contains("scan history must be at least 1"), "{e}");
        let e = scans(&CutoutParams::default(), 5, 0);
        assert!(e.contains("shard size must be at least 1"), "{e}");
        assert!(!out.exists(), "refused before writing anything");
        let mut unlabelled = seq.clone();
        unlabelled.labels.clear();
        let e = export_scans(&[unlabelled], &CutoutParams::default(), 5, 10, &out).unwrap_err().to_string();
        assert!(e.contains("no labelled frame"), "{e}");
    }
}
