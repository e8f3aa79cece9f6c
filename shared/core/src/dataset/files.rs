//! Line formats of the DROW v2 files. Every parse error names file, line and field.
//!
//! Each `read_*` opens a file and hands it to its `parse_*`, which reads any [`BufRead`] (a
//! file, bytes in memory, the fuzz targets' input): one parser per format.

use crate::error::{Error, Result};
use crate::pose::{heading, pose};
use crate::sensor::{is_no_return, SensorProfile, NO_RETURN};
use std::fmt::Write as _;
use std::io::{BufRead, BufReader};
use std::path::Path;
use super::{FrameIds, Odom, Polar, Scan};

/// The non-blank lines of `reader` with their 1-based line numbers; `origin` names the source
/// in errors (a file path, or whatever the bytes came from).
fn text_lines<'a>(reader: impl BufRead + 'a, origin: &'a Path) -> impl Iterator<Item = (usize, Result<String>)> + 'a {
    reader
        .lines()
        .enumerate()
        .map(move |(i, l)| (i + 1, l.map_err(|e| Error::io(origin, e))))
        .filter(|(_, l)| !matches!(l, Ok(s) if s.trim().is_empty()))
}

fn open(path: &Path) -> Result<BufReader<std::fs::File>> {
    std::fs::File::open(path).map(BufReader::new).map_err(|e| Error::io(path, e))
}

fn field<T: std::str::FromStr>(path: &Path, line: usize, name: &str, text: Option<&str>) -> Result<T>
where
    T::Err: std::fmt::Display,
{
    let text = text.ok_or_else(|| Error::parse(path, line, name, "missing"))?;
    text.trim().parse().map_err(|e| Error::parse(path, line, name, format!("'{}': {e}", text.trim())))
}

/// Reads a `.csv` of scans. Beam counts must equal the sensor's; NaN, inf, <= 0 and
/// values beyond 29.96 become the no-return marker 29.96.
pub fn read_scans(path: &Path, sensor: &SensorProfile) -> Result<Vec<Scan>> {
    parse_scans(open(path)?, path, sensor)
}

/// Parses the text of a `.csv` of scans (see [`read_scans`]); `path` names it in errors.
pub fn parse_scans(reader: impl BufRead, path: &Path, sensor: &SensorProfile) -> Result<Vec<Scan>> {
    let mut scans = Vec::new();
    for (line_no, line) in text_lines(reader, path) {
        let line = line?;
        let mut parts = line.split(',');
        let seq = field::<u64>(path, line_no, "seq", parts.next())?;
        let time = field::<f64>(path, line_no, "time", parts.next())?;
        // Every range takes at least two bytes (",x"): the line bounds the allocation, not the
        // sensor profile alone.
        let mut ranges = Vec::with_capacity(sensor.n_beams.min(line.len() / 2 + 1));
        for (i, text) in parts.enumerate() {
            let name = format!("r_{i}");
            let r: f32 = field(path, line_no, &name, Some(text))?;
            ranges.push(if is_no_return(r) { NO_RETURN } else { r });
        }
        if ranges.len() != sensor.n_beams {
            return Err(Error::BeamCount {
                path: path.to_path_buf(),
                line: line_no,
                sensor: sensor.name.clone(),
                expected: sensor.n_beams,
                got: ranges.len(),
            });
        }
        if let Some(prev) = scans.last().map(|s: &Scan| s.seq) {
            if seq <= prev {
                return Err(Error::parse(path, line_no, "seq", format!("{seq} does not increase (previous {prev})")));
            }
        }
        scans.push(Scan { seq, time, ranges });
    }
    if scans.is_empty() {
        return Err(Error::format(path, "no scans"));
    }
    Ok(scans)
}

/// Reads a `.wp/.wc/.wa` label file: `seq,[[r,phi],...]` per labelled frame.
pub fn read_labels(path: &Path) -> Result<Vec<(u64, Vec<Polar>)>> {
    parse_labels(open(path)?, path)
}

/// Parses the text of a label file (see [`read_labels`]); `path` names it in errors.
pub fn parse_labels(reader: impl BufRead, path: &Path) -> Result<Vec<(u64, Vec<Polar>)>> {
    let mut out = Vec::new();
    for (line_no, line) in text_lines(reader, path) {
        let line = line?;
        let (seq, rest) = line
            .split_once(',')
            .ok_or_else(|| Error::parse(path, line_no, "seq", "expected 'seq,[[r,phi],...]'"))?;
        let seq = field::<u64>(path, line_no, "seq", Some(seq))?;
        let objs: Vec<[f64; 2]> = serde_json::from_str(rest.trim())
            .map_err(|e| Error::parse(path, line_no, "annotations", format!("expected [[r,phi],...]: {e}")))?;
        for (k, [r, phi]) in objs.iter().enumerate() {
            if !(r.is_finite() && phi.is_finite() && *r >= 0.0) {
                return Err(Error::parse(path, line_no, format!("annotation {k}"), format!("bad position r={r}, phi={phi}")));
            }
        }
        out.push((seq, objs.into_iter().map(|[r, p]| (r, p)).collect()));
    }
    Ok(out)
}

/// Reads a `.odom2`: `seq,time,x,y,phi` per line.
pub fn read_odom(path: &Path) -> Result<Vec<Odom>> {
    parse_odom(open(path)?, path)
}

/// Parses the text of a `.odom2` (see [`read_odom`]); `path` names it in errors.
pub fn parse_odom(reader: impl BufRead, path: &Path) -> Result<Vec<Odom>> {
    let mut out: Vec<Odom> = Vec::new();
    for (line_no, line) in text_lines(reader, path) {
        let line = line?;
        let mut p = line.split(',');
        let seq = field(path, line_no, "seq", p.next())?;
        let time: f64 = field(path, line_no, "time", p.next())?;
        let x: f64 = field(path, line_no, "x", p.next())?;
        let y: f64 = field(path, line_no, "y", p.next())?;
        let phi: f64 = field(path, line_no, "phi", p.next())?;
        if p.next().is_some() {
            return Err(Error::parse(path, line_no, "line", "more than 5 fields (seq,time,x,y,phi)"));
        }
        if !(time.is_finite() && x.is_finite() && y.is_finite() && phi.is_finite()) {
            return Err(Error::parse(path, line_no, "pose", "non-finite value"));
        }
        if out.last().is_some_and(|l| time < l.time) {
            return Err(Error::parse(path, line_no, "time", "goes backwards"));
        }
        out.push(Odom { seq, time, pose: pose(x, y, phi) });
    }
    Ok(out)
}

fn write_file(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}

/// Writes scans as `seq,time,r...` with millimetre ranges, like the DROW files.
pub fn write_scans(path: &Path, scans: &[Scan]) -> Result<()> {
    let mut s = String::with_capacity(scans.len() * (scans.first().map_or(0, |x| x.ranges.len()) * 7 + 24));
    for scan in scans {
        write!(s, "{},{:.6}", scan.seq, scan.time).unwrap();
        for r in &scan.ranges {
            write!(s, ",{r:.3}").unwrap();
        }
        s.push('\n');
    }
    write_file(path, &s)
}

/// Writes a label file; an empty list writes `seq,[]` (a labelled frame without objects).
pub fn write_labels(path: &Path, rows: &[(u64, &[Polar])]) -> Result<()> {
    let mut s = String::new();
    for (seq, objs) in rows {
        write!(s, "{seq},[").unwrap();
        for (k, (r, phi)) in objs.iter().enumerate() {
            if k > 0 {
                s.push_str(", ");
            }
            // `{:?}` prints the shortest representation that round-trips.
            write!(s, "[{r:?}, {phi:?}]").unwrap();
        }
        s.push_str("]\n");
    }
    write_file(path, &s)
}

pub fn write_odom(path: &Path, odom: &[Odom]) -> Result<()> {
    let mut s = String::new();
    for o in odom {
        let t = o.pose.translation;
        writeln!(s, "{},{:.6},{:.9},{:.9},{:.9}", o.seq, o.time, t.x, t.y, heading(&o.pose)).unwrap();
    }
    write_file(path, &s)
}

/// One line of a `NAME.ids.jsonl`: the identities of a labelled frame's annotations, in the
/// order of its `.wc`, `.wa` and `.wp` lists.
#[derive(serde::Serialize, serde::Deserialize)]
struct IdsLine {
    seq: u64,
    wc: Vec<u64>,
    wa: Vec<u64>,
    wp: Vec<u64>,
}

/// Writes the identities of the labelled frames (`drow sim`'s tracking ground truth).
pub fn write_ids(path: &Path, ids: &std::collections::BTreeMap<u64, FrameIds>) -> Result<()> {
    let mut s = String::new();
    for (seq, f) in ids {
        let line = IdsLine { seq: *seq, wc: f.wheelchairs.clone(), wa: f.walkers.clone(), wp: f.persons.clone() };
        s.push_str(&serde_json::to_string(&line).expect("plain data serialises"));
        s.push('\n');
    }
    write_file(path, &s)
}

/// Reads a `NAME.ids.jsonl`; errors name the line.
pub fn read_ids(path: &Path) -> Result<std::collections::BTreeMap<u64, FrameIds>> {
    parse_ids(open(path)?, path)
}

/// Parses the text of a `NAME.ids.jsonl` (see [`read_ids`]); `path` names it in errors.
pub fn parse_ids(reader: impl BufRead, path: &Path) -> Result<std::collections::BTreeMap<u64, FrameIds>> {
    let mut out = std::collections::BTreeMap::new();
    for (line_no, line) in text_lines(reader, path) {
        let line = line?;
        if line.trim().is_empty() {
            continue;
        }
        let l: IdsLine = serde_json::from_str(&line).map_err(|e| Error::parse(path, line_no, "identities", e.to_string()))?;
        if out.insert(l.seq, FrameIds { wheelchairs: l.wc, walkers: l.wa, persons: l.wp }).is_some() {
            return Err(Error::parse(path, line_no, "seq", format!("frame {} listed twice", l.seq)));
        }
    }
    Ok(out)
}
