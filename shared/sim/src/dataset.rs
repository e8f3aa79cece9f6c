//! Simulated DROW v2 datasets: sequences of [`Simulator`] frames written with
//! [`Sequence::save`], flat or split into `train/ val/ test/` with disjoint worlds.

use drow_core::dataset::{with_ext, write_ids, FrameIds, Scan, Sequence};
use drow_core::error::{Error, Result};
use drow_core::sensor::SensorProfile;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use super::{LabelPolicy, Simulator, WorldConfig};

/// What to simulate and where to write it.
#[derive(Clone, Debug)]
pub struct DatasetSpec {
    /// Output directory.
    pub out: PathBuf,
    /// Number of sequences.
    pub sequences: usize,
    /// Scans per sequence.
    pub frames: usize,
    /// Master seed.
    pub seed: u64,
    /// Scanners, assigned to sequences in turn.
    pub profiles: Vec<SensorProfile>,
    /// World preset.
    pub world: WorldConfig,
    /// Write `train/ val/ test/` (disjoint worlds) instead of a flat directory.
    pub split: bool,
    /// With `split`, write only this split (`train`, `val` or `test`): the same worlds and
    /// sequence indices as the full split, so it re-scans a split with other sensor profiles.
    pub only_split: Option<String>,
    /// Annotation policy.
    pub policy: LabelPolicy,
}

/// The `PREFIX.sim.json` written beside each simulated sequence: how to make it again.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimInfo {
    /// World preset name.
    pub world: String,
    /// Seed of this sequence's world, people, robot and noise.
    pub world_seed: u64,
    /// Master seed of the dataset.
    pub seed: u64,
    /// Sensor profile name.
    pub profile: String,
    /// Split (`train`, `val`, `test`) or none.
    pub split: Option<String>,
    /// Scans.
    pub frames: usize,
    /// Whether the robot drove.
    pub robot_driving: bool,
}

/// Sensor profiles from a `--profile` argument: a name or TOML path, a comma list of them,
/// or `mix` for every built-in profile.
pub fn parse_profiles(arg: &str) -> Result<Vec<SensorProfile>> {
    if arg == "mix" {
        return SensorProfile::builtin_names().map(SensorProfile::load).collect();
    }
    let profiles: Vec<SensorProfile> =
        arg.split(',').map(str::trim).filter(|s| !s.is_empty()).map(SensorProfile::load).collect::<Result<_>>()?;
    if profiles.is_empty() {
        return Err(Error::Invalid(format!("--profile '{arg}' names no sensor profile")));
    }
    Ok(profiles)
}

/// SplitMix64: decorrelates neighbouring seeds.
fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of sequence `index` of `split` (0: flat or train, 1: val, 2: test).
pub fn sequence_seed(seed: u64, split: u64, index: u64) -> u64 {
    mix64(mix64(seed) ^ mix64((split << 32) | index))
}

/// Simulates `frames` scans and packs them as a [`Sequence`] named `name` (labels on the
/// frames `policy` picks, odometry on every frame).
pub fn simulate_sequence(name: &str, world: &WorldConfig, profile: &SensorProfile, seed: u64, frames: usize, policy: LabelPolicy) -> (Sequence, BTreeMap<u64, FrameIds>, bool) {
    let mut sim = Simulator::new(world, profile.clone(), seed).with_label_policy(policy);
    let driving = sim.robot().driving;
    let mut scans = Vec::with_capacity(frames);
    let mut odom = Vec::with_capacity(frames);
    let (mut labels, mut ids) = (BTreeMap::new(), BTreeMap::new());
    for _ in 0..frames {
        let f = sim.step();
        if f.labelled {
            labels.insert(f.seq, f.labels);
            ids.insert(f.seq, f.ids);
        }
        odom.push(f.odom);
        scans.push(Scan { seq: f.seq, time: f.time, ranges: f.ranges });
    }
    let seq = Sequence { name: name.to_string(), prefix: PathBuf::from(name), sensor: profile.clone(), scans, labels, odom: Some(odom) };
    (seq, ids, driving)
}

/// One sequence to make.
struct Job {
    prefix: PathBuf,
    split: Option<&'static str>,
    seed: u64,
    profile: SensorProfile,
}

/// Sizes of the train, val and test splits of `n` sequences (60/20/20, at least one each).
pub fn split_sizes(n: usize) -> Result<[usize; 3]> {
    if n < 3 {
        return Err(Error::Invalid(format!("--split needs at least 3 sequences (one per split), got {n}")));
    }
    let small = (n / 5).max(1);
    Ok([n - 2 * small, small, small])
}

/// `WORLD_sSEED_INDEX_PROFILE`: unique across datasets made from other worlds or seeds, so
/// several of them can be evaluated together (`drow eval --data a/test b/test`).
pub fn sequence_name(world: &str, seed: u64, index: usize, profile: &str) -> String {
    let clean = |s: &str| s.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '-' }).collect::<String>();
    format!("{}_s{seed}_{index:03}_{}", clean(world), clean(profile))
}

/// Writes the dataset; returns the prefixes written, in order.
pub fn write_dataset(spec: &DatasetSpec) -> Result<Vec<PathBuf>> {
    if spec.sequences == 0 || spec.frames == 0 {
        return Err(Error::Invalid(format!("need at least one sequence and one frame (got {} x {})", spec.sequences, spec.frames)));
    }
    if spec.profiles.is_empty() {
        return Err(Error::Invalid("no sensor profile given".into()));
    }
    let mut jobs = Vec::with_capacity(spec.sequences);
    let splits: Vec<(Option<&'static str>, u64, usize)> = if spec.split {
        let [tr, va, te] = split_sizes(spec.sequences)?;
        vec![(Some("train"), 0, tr), (Some("val"), 1, va), (Some("test"), 2, te)]
    } else {
        vec![(None, 0, spec.sequences)]
    };
    if let Some(only) = &spec.only_split {
        if !spec.split {
            return Err(Error::Invalid(format!("only split '{only}' needs a split dataset (--split)")));
        }
        if !splits.iter().any(|(s, _, _)| *s == Some(only.as_str())) {
            return Err(Error::Invalid(format!("only split '{only}': need train, val or test")));
        }
    }
    let mut index = 0usize;
    for (split, code, count) in splits {
        for k in 0..count {
            let profile = spec.profiles[index % spec.profiles.len()].clone();
            let name = sequence_name(&spec.world.name, spec.seed, index, &profile.name);
            let dir = match split {
                Some(s) => spec.out.join(s),
                None => spec.out.clone(),
            };
            // Skipped splits still take their indices: names and profiles stay those of the full split.
            if spec.only_split.as_deref().is_none_or(|only| split == Some(only)) {
                jobs.push(Job { prefix: dir.join(name), split, seed: sequence_seed(spec.seed, code, k as u64), profile });
            }
            index += 1;
        }
    }
    std::fs::create_dir_all(&spec.out).map_err(|e| Error::io(&spec.out, e))?;
    // Sequences are independent: make them on all cores, each from its own seed.
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get()).min(jobs.len());
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<Result<()>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                scope.spawn(|| -> Result<()> {
                    loop {
                        let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let Some(job) = jobs.get(k) else { return Ok(()) };
                        write_one(spec, job)?;
                    }
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap_or_else(|_| Err(Error::Invalid("simulation thread panicked".into())))).collect()
    });
    results.into_iter().collect::<Result<Vec<()>>>()?;
    Ok(jobs.into_iter().map(|j| j.prefix).collect())
}

fn write_one(spec: &DatasetSpec, job: &Job) -> Result<()> {
    let name = job.prefix.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let (seq, ids, driving) = simulate_sequence(&name, &spec.world, &job.profile, job.seed, spec.frames, spec.policy);
    seq.save(&job.prefix)?;
    write_ids(&with_ext(&job.prefix, "ids.jsonl"), &ids)?;
    let info = SimInfo {
        world: spec.world.name.clone(),
        world_seed: job.seed,
        seed: spec.seed,
        profile: job.profile.name.clone(),
        split: job.split.map(str::to_string),
        frames: spec.frames,
        robot_driving: driving,
    };
    let path = with_ext(&job.prefix, "sim.json");
    let text = serde_json::to_string_pretty(&info).expect("serialisable") + "\n";
    std::fs::write(&path, text).map_err(|e| Error::io(&path, e))
}

/// Reads a sequence's `PREFIX.sim.json`.
pub fn read_sim_info(prefix: &Path) -> Result<SimInfo> {
    let path = with_ext(prefix, "sim.json");
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::format(&path, e.to_string()))
}

#[cfg(test)]
mod tests {
    use drow_core::dataset::{resolve_prefixes, split_of};
    use super::*;

    fn spec(out: &Path, split: bool) -> DatasetSpec {
        DatasetSpec {
            out: out.to_path_buf(),
            sequences: 3,
            frames: 40,
            seed: 7,
            profiles: parse_profiles("sick-s300,hokuyo-leigh").unwrap(),
            world: WorldConfig::care_home(),
            split,
            only_split: None,
            policy: LabelPolicy::default(),
        }
    }

    #[test]
    fn same_arguments_byte_identical_files() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let pa = write_dataset(&spec(a.path(), false)).unwrap();
        write_dataset(&spec(b.path(), false)).unwrap();
        for prefix in &pa {
            for ext in ["csv", "wp", "wc", "wa", "odom2", "sensor.json", "sim.json", "ids.jsonl"] {
                let fa = with_ext(prefix, ext);
                let fb = b.path().join(fa.strip_prefix(a.path()).unwrap());
                assert_eq!(std::fs::read(&fa).unwrap(), std::fs::read(&fb).unwrap(), "{}", fa.display());
            }
        }
        let mut other = spec(b.path(), false);
        other.seed = 8;
        let po = write_dataset(&other).unwrap();
        assert_ne!(po[0].file_name(), pa[0].file_name(), "the seed is part of the name");
        assert_ne!(std::fs::read(with_ext(&pa[0], "csv")).unwrap(), std::fs::read(with_ext(&po[0], "csv")).unwrap());
    }

    #[test]
    fn written_sequences_load_with_protocol_labels() {
        let dir = tempfile::tempdir().unwrap();
        let prefixes = write_dataset(&spec(dir.path(), false)).unwrap();
        assert_eq!(resolve_prefixes(&[dir.path().to_path_buf()]).unwrap(), prefixes);
        for (k, p) in prefixes.iter().enumerate() {
            let s = Sequence::load(p, None).unwrap();
            assert_eq!(s.scans.len(), 40);
            assert_eq!(s.sensor.n_beams, if k % 2 == 0 { 450 } else { 768 }, "profiles alternate");
            assert_eq!(s.labels.keys().copied().collect::<Vec<_>>(), vec![0, 5, 10, 15, 20, 25, 30, 35]);
            assert_eq!(s.odom.as_ref().unwrap().len(), 40);
            assert_eq!(s.identities().unwrap().unwrap().len(), s.labels.len(), "identities of every labelled frame");
        }
    }

    #[test]
    fn identities_follow_each_body_from_frame_to_frame() {
        let policy = LabelPolicy::every(1);
        let (seq, ids, _) = simulate_sequence("ids", &WorldConfig::care_home(), &SensorProfile::drow_s300(), 3, 60, policy);
        let persons: Vec<(u64, (f64, f64))> = seq
            .labels
            .iter()
            .flat_map(|(s, l)| ids[s].persons.iter().copied().zip(l.persons.iter().map(|&(r, phi)| drow_core::geometry::rphi_to_xy(r, phi))).map(move |p| (*s, p)))
            .map(|(s, (id, xy))| (s * 1000 + id, xy))
            .collect();
        assert!(persons.len() > 30, "people in the care home: {}", persons.len());
        // The same identity in consecutive frames moves at walking speed at most.
        let by_key: BTreeMap<u64, (f64, f64)> = persons.iter().copied().collect();
        let mut pairs = 0;
        for (key, (x, y)) in &by_key {
            if let Some((nx, ny)) = by_key.get(&(key + 1000)) {
                pairs += 1;
                assert!((nx - x).hypot(ny - y) < 0.3, "identity {} jumped {:.2} m in one scan", key % 1000, (nx - x).hypot(ny - y));
            }
        }
        assert!(pairs > 20, "identities recur from frame to frame: {pairs} pairs");
    }

    #[test]
    fn split_worlds_are_disjoint() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = spec(dir.path(), true);
        s.sequences = 6;
        s.frames = 5;
        let prefixes = write_dataset(&s).unwrap();
        let mut seeds: BTreeMap<&str, Vec<u64>> = BTreeMap::new();
        for p in &prefixes {
            let info = read_sim_info(p).unwrap();
            assert_eq!(info.split.as_deref(), split_of(p));
            seeds.entry(split_of(p).unwrap()).or_default().push(info.world_seed);
        }
        assert_eq!(seeds.values().map(Vec::len).collect::<Vec<_>>(), vec![1, 4, 1], "test, train, val");
        let all: Vec<u64> = seeds.values().flatten().copied().collect();
        let mut unique = all.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), all.len(), "every sequence has its own world");
        assert!(split_sizes(2).is_err());
    }

    #[test]
    fn one_split_rescanned_with_another_profile_keeps_its_worlds() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let mut full = spec(a.path(), true);
        full.sequences = 5;
        full.frames = 5;
        let all = write_dataset(&full).unwrap();
        let mut rescan = DatasetSpec {
            out: b.path().to_path_buf(),
            profiles: parse_profiles("generic-360").unwrap(),
            only_split: Some("test".into()),
            ..full
        };
        let test = write_dataset(&rescan).unwrap();
        let full_test: Vec<&PathBuf> = all.iter().filter(|p| split_of(p) == Some("test")).collect();
        assert_eq!(test.len(), full_test.len());
        assert_eq!(resolve_prefixes(&[b.path().to_path_buf()]).unwrap(), test, "nothing but the test split written");
        for (p, q) in test.iter().zip(full_test) {
            let (new, old) = (read_sim_info(p).unwrap(), read_sim_info(q).unwrap());
            assert_eq!((new.world_seed, new.split.as_deref()), (old.world_seed, Some("test")));
            assert_eq!(new.profile, "generic-360");
            let stem = |p: &Path| p.file_name().unwrap().to_string_lossy().rsplit_once('_').unwrap().0.to_string();
            assert_eq!(stem(p), stem(q), "same world and index in the name");
        }
        rescan.only_split = Some("tset".into());
        assert!(write_dataset(&rescan).unwrap_err().to_string().contains("tset"));
        rescan.only_split = Some("test".into());
        rescan.split = false;
        assert!(write_dataset(&rescan).unwrap_err().to_string().contains("--split"));
    }

    #[test]
    fn profile_lists() {
        assert_eq!(parse_profiles("mix").unwrap().len(), SensorProfile::builtin_names().count());
        let e = parse_profiles("sick-s300,nope").unwrap_err().to_string();
        assert!(e.contains("nope"), "{e}");
    }
}
