//! The DROW v2 dataset layout, reading and writing.
//!
//! A *sequence* is a set of files sharing a prefix: `PREFIX.csv` (scans, `seq,time,r...`),
//! `PREFIX.wp/.wc/.wa` (person/wheelchair/walker labels, `seq,[[r,phi],...]`),
//! `PREFIX.odom2` (`seq,time,x,y,phi`) and optionally `PREFIX.sensor.json` (geometry).
//! A *dataset* is a directory of sequences, flat or split into `train/ val/ test/`.

mod files;

pub use files::*;

use crate::error::{Error, Result};
use crate::pose::Pose;
use crate::sensor::SensorProfile;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Object classes in network-output order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
#[repr(u8)]
pub enum Class {
    Background = 0,
    Wheelchair = 1,
    Walker = 2,
    Person = 3,
}

impl Class {
    pub const FOREGROUND: [Class; 3] = [Class::Wheelchair, Class::Walker, Class::Person];
    pub const ALL: [Class; 4] = [Class::Background, Class::Wheelchair, Class::Walker, Class::Person];

    /// Label file extension of the class.
    pub fn extension(self) -> &'static str {
        match self {
            Class::Background => "",
            Class::Wheelchair => "wc",
            Class::Walker => "wa",
            Class::Person => "wp",
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Class::Background => "background",
            Class::Wheelchair => "wheelchair",
            Class::Walker => "walker",
            Class::Person => "person",
        }
    }
    pub fn index(self) -> usize {
        self as usize
    }
    /// The foreground class a distribution `[background, wheelchair, walker, person]` finds
    /// likeliest (of equals, the later).
    pub fn likeliest_foreground(probs: &[f64; 4]) -> Class {
        let k = (1..4).max_by(|&a, &b| probs[a].total_cmp(&probs[b])).expect("three foreground classes");
        Class::FOREGROUND[k - 1]
    }
    pub fn from_index(i: usize) -> Option<Class> {
        Class::ALL.get(i).copied()
    }
}

/// One laser scan: a row of a `.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct Scan {
    pub seq: u64,
    pub time: f64,
    /// Ranges in metres, beam 0 rightmost; no-returns normalised to [`crate::sensor::NO_RETURN`].
    pub ranges: Vec<f32>,
}

/// One odometry sample: a row of a `.odom2` (`seq,time,x,y,phi`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Odom {
    pub seq: u64,
    pub time: f64,
    /// The robot's pose in the odometry frame.
    pub pose: Pose,
}

/// Polar position `(r, phi)` of an annotated object centre.
pub type Polar = (f64, f64);

/// Something per annotation of one frame, by class: its position ([`FrameLabels`]) or its
/// identity ([`FrameIds`]), in the label files' order.
#[derive(Clone, Debug, PartialEq)]
pub struct PerClass<T> {
    pub wheelchairs: Vec<T>,
    pub walkers: Vec<T>,
    pub persons: Vec<T>,
}

impl<T> Default for PerClass<T> {
    fn default() -> Self {
        PerClass { wheelchairs: Vec::new(), walkers: Vec::new(), persons: Vec::new() }
    }
}

/// The annotations of one labelled frame, by class.
pub type FrameLabels = PerClass<Polar>;

/// The identities of one frame's annotations, by class, aligned with its [`FrameLabels`]: the
/// ground truth of tracking, which `drow sim` writes beside the DROW files (`NAME.ids.jsonl`).
pub type FrameIds = PerClass<u64>;

impl<T: Copy> PerClass<T> {
    pub fn of(&self, class: Class) -> &[T] {
        match class {
            Class::Wheelchair => &self.wheelchairs,
            Class::Walker => &self.walkers,
            Class::Person => &self.persons,
            Class::Background => &[],
        }
    }
    pub fn of_mut(&mut self, class: Class) -> &mut Vec<T> {
        match class {
            Class::Wheelchair => &mut self.wheelchairs,
            Class::Walker => &mut self.walkers,
            Class::Person | Class::Background => &mut self.persons,
        }
    }
    /// All annotations with their class.
    pub fn iter(&self) -> impl Iterator<Item = (Class, T)> + '_ {
        Class::FOREGROUND.into_iter().flat_map(move |c| self.of(c).iter().map(move |p| (c, *p)))
    }
    pub fn is_empty(&self) -> bool {
        self.wheelchairs.is_empty() && self.walkers.is_empty() && self.persons.is_empty()
    }
}

/// A recorded (or simulated) sequence and everything known about it.
#[derive(Clone, Debug)]
pub struct Sequence {
    /// File name without extension, e.g. `leigh_pos1`.
    pub name: String,
    /// Path prefix the files share (without extension).
    pub prefix: PathBuf,
    pub sensor: SensorProfile,
    pub scans: Vec<Scan>,
    /// Labels of the labelled frames, keyed by the scan's `seq`.
    pub labels: BTreeMap<u64, FrameLabels>,
    /// Odometry, when a `.odom2` exists.
    pub odom: Option<Vec<Odom>>,
}

impl Sequence {
    /// Loads `PREFIX.csv` and whatever label, odometry and sensor files exist beside it.
    /// `sensor` is the geometry to assume when no `.sensor.json` is present (default: S300).
    pub fn load(prefix: impl AsRef<Path>, sensor: Option<&SensorProfile>) -> Result<Self> {
        let prefix = strip_known_extension(prefix.as_ref());
        let name = prefix.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let json = with_ext(&prefix, "sensor.json");
        let sensor = if json.exists() {
            SensorProfile::from_sensor_json(&json)?
        } else {
            sensor.cloned().unwrap_or_else(SensorProfile::drow_s300)
        };
        let csv = with_ext(&prefix, "csv");
        let scans = read_scans(&csv, &sensor)?;
        let mut labels: BTreeMap<u64, FrameLabels> = BTreeMap::new();
        for class in Class::FOREGROUND {
            let path = with_ext(&prefix, class.extension());
            if !path.exists() {
                continue;
            }
            for (seq, objs) in read_labels(&path)? {
                labels.entry(seq).or_default().of_mut(class).extend(objs);
            }
        }
        let odom_path = with_ext(&prefix, "odom2");
        let odom = if odom_path.exists() { Some(read_odom(&odom_path)?) } else { None };
        let seq = Sequence { name, prefix, sensor, scans, labels, odom };
        seq.check_labels_refer_to_scans()?;
        Ok(seq)
    }

    fn check_labels_refer_to_scans(&self) -> Result<()> {
        if let Some((&seq, _)) = self.labels.iter().find(|(s, _)| self.row_of_seq(**s).is_none()) {
            return Err(Error::format(
                with_ext(&self.prefix, "wp"),
                format!("labelled frame seq {seq} has no scan in {}", with_ext(&self.prefix, "csv").display()),
            ));
        }
        Ok(())
    }

    /// Writes every file of the sequence under `prefix` (creating parent directories).
    pub fn save(&self, prefix: impl AsRef<Path>) -> Result<()> {
        let prefix = prefix.as_ref();
        if let Some(dir) = prefix.parent() {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        write_scans(&with_ext(prefix, "csv"), &self.scans)?;
        for class in Class::FOREGROUND {
            let rows: Vec<(u64, &[Polar])> = self.labels.iter().map(|(s, l)| (*s, l.of(class))).collect();
            write_labels(&with_ext(prefix, class.extension()), &rows)?;
        }
        if let Some(odom) = &self.odom {
            write_odom(&with_ext(prefix, "odom2"), odom)?;
        }
        let json = with_ext(prefix, "sensor.json");
        let text = serde_json::to_string_pretty(&self.sensor.to_sensor_json()).expect("serialisable");
        std::fs::write(&json, text + "\n").map_err(|e| Error::io(&json, e))
    }

    /// The identities of the annotations (`PREFIX.ids.jsonl`, which `drow sim` writes), checked
    /// against the labels: `None` where the file is absent (real recordings).
    pub fn identities(&self) -> Result<Option<BTreeMap<u64, FrameIds>>> {
        let path = with_ext(&self.prefix, "ids.jsonl");
        if !path.exists() {
            return Ok(None);
        }
        let ids = read_ids(&path)?;
        for (seq, labels) in &self.labels {
            let frame = ids.get(seq);
            for class in Class::FOREGROUND {
                let n = frame.map_or(0, |f| f.of(class).len());
                if n != labels.of(class).len() {
                    return Err(Error::format(
                        &path,
                        format!("frame {seq}: {n} {class:?} identities for {} labels", labels.of(class).len()),
                    ));
                }
            }
        }
        Ok(Some(ids))
    }

    /// Row index of the scan with this `seq`.
    pub fn row_of_seq(&self, seq: u64) -> Option<usize> {
        // Scans are in file order, which is seq order in every DROW file; fall back to a scan.
        self.scans
            .binary_search_by_key(&seq, |s| s.seq)
            .ok()
            .or_else(|| self.scans.iter().position(|s| s.seq == seq))
    }

    /// Rows of the labelled frames, in file order.
    pub fn labelled_rows(&self) -> Vec<usize> {
        let mut rows: Vec<usize> = self.labels.keys().filter_map(|s| self.row_of_seq(*s)).collect();
        rows.sort_unstable();
        rows
    }

    /// Labels of the scan at `row`, if that frame is labelled.
    pub fn labels_at(&self, row: usize) -> Option<&FrameLabels> {
        self.labels.get(&self.scans.get(row)?.seq)
    }

    /// Odometry pose at the time of scan `row`, interpolated in time ([`interpolate_pose`]);
    /// `None` without odometry. Zero motion is the caller's default.
    pub fn pose_at(&self, row: usize) -> Option<Pose> {
        let odom = self.odom.as_ref()?;
        let t = self.scans.get(row)?.time;
        Some(interpolate_pose(odom, t))
    }
}

/// Pose at time `t`, between the two samples around it ([`crate::pose::interpolate`]: the
/// heading along the shorter arc), clamped to the ends of the odometry.
pub fn interpolate_pose(odom: &[Odom], t: f64) -> Pose {
    let k = odom.partition_point(|o| o.time <= t);
    match (k.checked_sub(1).and_then(|i| odom.get(i)), odom.get(k)) {
        (None, None) => Pose::identity(),
        (Some(a), None) | (None, Some(a)) => a.pose,
        (Some(a), Some(b)) => {
            let span = b.time - a.time;
            let w = if span > 0.0 { (t - a.time) / span } else { 0.0 };
            // Rebuilt from (x, y, heading), the form the frame header carries: the offline
            // detector and the services then see bit-identical poses and headings.
            let p = crate::pose::interpolate(&a.pose, &b.pose, w);
            crate::pose::pose(p.translation.x, p.translation.y, crate::pose::heading(&p))
        }
    }
}

/// `PREFIX` + `.ext`.
pub fn with_ext(prefix: &Path, ext: &str) -> PathBuf {
    let mut s = prefix.as_os_str().to_owned();
    s.push(".");
    s.push(ext);
    PathBuf::from(s)
}

fn strip_known_extension(p: &Path) -> PathBuf {
    let s = p.to_string_lossy();
    for ext in [".csv", ".wp", ".wc", ".wa", ".odom2", ".sensor.json"] {
        if let Some(stem) = s.strip_suffix(ext) {
            return PathBuf::from(stem);
        }
    }
    p.to_path_buf()
}

/// Expands command-line data arguments — sequence prefixes, `.csv` files, or dataset
/// directories (flat, or with `train/ val/ test/`) — into sequence prefixes, sorted per argument.
pub fn resolve_prefixes(args: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for arg in args {
        if arg.is_dir() {
            let mut found = Vec::new();
            collect_csv_prefixes(arg, &mut found)?;
            if found.is_empty() {
                return Err(Error::format(arg, "directory holds no DROW sequence (*.csv)"));
            }
            found.sort();
            out.extend(found);
        } else {
            let prefix = strip_known_extension(arg);
            if !with_ext(&prefix, "csv").exists() {
                return Err(Error::format(arg, format!("no sequence: {} does not exist", with_ext(&prefix, "csv").display())));
            }
            out.push(prefix);
        }
    }
    Ok(out)
}

fn collect_csv_prefixes(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    for entry in entries {
        let path = entry.map_err(|e| Error::io(dir, e))?.path();
        if path.is_dir() {
            collect_csv_prefixes(&path, out)?;
        } else if path.extension().is_some_and(|e| e == "csv") {
            out.push(path.with_extension(""));
        }
    }
    Ok(())
}

/// Loads every sequence the arguments name (see [`resolve_prefixes`]).
pub fn load_sequences(args: &[PathBuf], sensor: Option<&SensorProfile>) -> Result<Vec<Sequence>> {
    resolve_prefixes(args)?.iter().map(|p| Sequence::load(p, sensor)).collect()
}

/// A dataset directory's split of a sequence (`train`, `val`, `test`), from its parent folder.
pub fn split_of(prefix: &Path) -> Option<&'static str> {
    let parent = prefix.parent()?.file_name()?.to_str()?;
    ["train", "val", "test"].into_iter().find(|s| *s == parent)
}

#[cfg(test)]
mod tests {
    use crate::sensor::NO_RETURN;
    use super::*;

    fn sensor(n: usize) -> SensorProfile {
        let mut s = SensorProfile::drow_s300();
        s.n_beams = n;
        s
    }

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn sequence_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), "a.csv", "0,0.0,1.0,2.0,29.96\n1,0.08,1.1,nan,-1\n2,0.16,inf,2.0,3.0\n");
        write(dir.path(), "a.wp", "1,[[1.5, 0.1], [2.0, -0.2]]\n2,[]\n");
        write(dir.path(), "a.wc", "1,[]\n");
        write(dir.path(), "a.odom2", "0,0.0,0,0,0\n1,0.1,1,0,0.5\n");
        let s = Sequence::load(dir.path().join("a"), Some(&sensor(3))).unwrap();
        assert_eq!(s.scans.len(), 3);
        assert_eq!(s.scans[1].ranges, vec![1.1, NO_RETURN, NO_RETURN], "NaN and <= 0 are no-returns");
        assert_eq!(s.scans[2].ranges[0], NO_RETURN);
        assert_eq!(s.labelled_rows(), vec![1, 2]);
        assert_eq!(s.labels_at(1).unwrap().persons.len(), 2);
        assert!(s.labels_at(2).unwrap().is_empty());
        assert!(s.labels_at(0).is_none());
        let pose = s.pose_at(1).unwrap();
        assert!((pose.translation.x - 0.8).abs() < 1e-12 && (crate::pose::heading(&pose) - 0.4).abs() < 1e-12);

        let out = dir.path().join("copy/b");
        s.save(&out).unwrap();
        let t = Sequence::load(&out, None).unwrap();
        assert_eq!(t.name, "b");
        assert_eq!(t.sensor.n_beams, 3, ".sensor.json carries the geometry");
        assert_eq!(t.scans, s.scans);
        assert_eq!(t.labels, s.labels);
        assert_eq!(t.odom, s.odom);
        assert_eq!(resolve_prefixes(&[dir.path().join("copy")]).unwrap(), vec![out.clone()]);

        // Identities: absent for a real recording, read and checked against the labels.
        assert_eq!(t.identities().unwrap(), None);
        let ids: BTreeMap<u64, FrameIds> = t.labels.iter().map(|(s, l)| (*s, FrameIds { persons: (0..l.persons.len() as u64).collect(), ..Default::default() })).collect();
        let path = with_ext(&out, "ids.jsonl");
        write_ids(&path, &ids).unwrap();
        assert_eq!(t.identities().unwrap(), Some(ids.clone()));
        let mut short = ids;
        short.values_mut().next().unwrap().persons.pop();
        write_ids(&path, &short).unwrap();
        let e = t.identities().unwrap_err().to_string();
        assert!(e.contains("b.ids.jsonl") && e.contains("Person identities for 2 labels"), "{e}");
        std::fs::write(&path, "{\"seq\": 1}\n").unwrap();
        let e = t.identities().unwrap_err().to_string();
        assert!(e.contains("b.ids.jsonl:1"), "{e}");
    }

    #[test]
    fn beam_count_mismatch_is_an_error_naming_the_line() {
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), "a.csv", "0,0.0,1.0,2.0,3.0\n1,0.1,1.0,2.0\n");
        let e = Sequence::load(dir.path().join("a"), Some(&sensor(3))).unwrap_err().to_string();
        assert!(e.contains("a.csv:2") && e.contains("2 beams") && e.contains("has 3"), "{e}");
    }

    #[test]
    fn malformed_fields_are_named() {
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), "a.csv", "0,0.0,1.0,x,3.0\n");
        let e = Sequence::load(dir.path().join("a"), Some(&sensor(3))).unwrap_err().to_string();
        assert!(e.contains("a.csv:1") && e.contains("r_1") && e.contains("'x'"), "{e}");

        write(dir.path(), "b.csv", "0,0.0,1.0,2.0,3.0\n");
        write(dir.path(), "b.wp", "0,[[1.0, 0.1]\n");
        let e = Sequence::load(dir.path().join("b"), Some(&sensor(3))).unwrap_err().to_string();
        assert!(e.contains("b.wp:1") && e.contains("annotations"), "{e}");

        write(dir.path(), "c.csv", "0,0.0,1.0,2.0,3.0\n");
        write(dir.path(), "c.wp", "7,[]\n");
        let e = Sequence::load(dir.path().join("c"), Some(&sensor(3))).unwrap_err().to_string();
        assert!(e.contains("seq 7"), "{e}");

        write(dir.path(), "d.csv", "0,0.0,1.0,2.0,3.0\n");
        write(dir.path(), "d.odom2", "0,0.0,0,0\n");
        let e = Sequence::load(dir.path().join("d"), Some(&sensor(3))).unwrap_err().to_string();
        assert!(e.contains("d.odom2:1") && e.contains("phi"), "{e}");

        let e = Sequence::load(dir.path().join("missing"), None).unwrap_err().to_string();
        assert!(e.contains("missing.csv"), "{e}");
    }

    /// The `parse_*` entry points read bytes as the file readers do (the fuzz targets use them);
    /// a profile built in code with an absurd beam count no longer makes the reader reserve
    /// that many ranges per line.
    #[test]
    fn parsers_read_bytes_and_bound_their_allocations() {
        let scans = parse_scans(&b"0,0.0,1.0,2.0,3.0\n\n1,0.1,1.0,2.0,29.96\n"[..], Path::new("m.csv"), &sensor(3)).unwrap();
        assert_eq!((scans.len(), scans[1].ranges[2]), (2, NO_RETURN));
        let e = parse_scans(&b"0,0.0,1.0\n"[..], Path::new("m.csv"), &sensor(usize::MAX / 8)).unwrap_err().to_string();
        assert!(e.contains("m.csv:1") && e.contains("has 1"), "{e}");
        let e = parse_scans(&b"0,0.0,\xff\n"[..], Path::new("m.csv"), &sensor(3)).unwrap_err().to_string();
        assert!(e.contains("m.csv"), "{e}");
        assert_eq!(parse_labels(&b"3,[[1.0, 0.5]]\n"[..], Path::new("m.wp")).unwrap(), vec![(3, vec![(1.0, 0.5)])]);
        assert_eq!(parse_odom(&b"0,0.5,1,2,0\n"[..], Path::new("m.odom2")).unwrap().len(), 1);
        assert!(parse_ids(&b"{\"seq\": 1, \"wc\": [], \"wa\": [], \"wp\": [4]}\n"[..], Path::new("m.ids.jsonl")).unwrap().contains_key(&1));
    }
}
