//! Detections as JSON lines — the exchange format of `drow detect`, the services' JSON sink,
//! `drow eval` and `drow render`:
//! `{"sequence": NAME, "seq": N, "x": m, "y": m, "probs": [bg, wc, wa, wp]}` (DROW x/y).

use crate::error::{Error, Result};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::io::{BufRead, Write};
use std::path::Path;

/// One detection of one frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Sequence file name without extension.
    pub sequence: String,
    /// The scan's `seq` column.
    pub seq: u64,
    /// Position in the DROW frame (x right, y forward), metres.
    pub x: f64,
    pub y: f64,
    /// Class distribution `[background, wheelchair, walker, person]`.
    pub probs: [f64; 4],
    /// Number of votes that formed it, when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub votes: Option<u32>,
}

/// Reads a JSON-lines file of `what`s (blank lines skipped), with `check` on each; errors name
/// the line. The detections' format, and the same for `drow track`'s records.
pub fn read_json_lines<T: DeserializeOwned>(path: &Path, what: &str, check: impl Fn(&T) -> std::result::Result<(), String>) -> Result<Vec<T>> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut out = Vec::new();
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.map_err(|e| Error::io(path, e))?;
        if line.trim().is_empty() {
            continue;
        }
        let item: T = serde_json::from_str(&line).map_err(|e| Error::parse(path, i + 1, what, e.to_string()))?;
        check(&item).map_err(|m| Error::parse(path, i + 1, what, m))?;
        out.push(item);
    }
    Ok(out)
}

/// Reads a JSON-lines detection file; errors name the line.
pub fn read_jsonl(path: &Path) -> Result<Vec<Detection>> {
    read_json_lines(path, "detection", |d: &Detection| {
        if d.x.is_finite() && d.y.is_finite() && d.probs.iter().all(|p| p.is_finite()) {
            Ok(())
        } else {
            Err("non-finite value".into())
        }
    })
}

/// Writes items as JSON lines.
pub fn write_json_lines<T: Serialize>(mut w: impl Write, items: &[T]) -> std::io::Result<()> {
    for item in items {
        serde_json::to_writer(&mut w, item)?;
        w.write_all(b"\n")?;
    }
    Ok(())
}

/// Writes detections as JSON lines.
pub fn write_jsonl(w: impl Write, dets: &[Detection]) -> std::io::Result<()> {
    write_json_lines(w, dets)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.jsonl");
        let d = Detection { sequence: "s".into(), seq: 3, x: 1.0, y: 2.0, probs: [0.1, 0.2, 0.3, 0.4], votes: Some(7) };
        let mut buf = Vec::new();
        write_jsonl(&mut buf, std::slice::from_ref(&d)).unwrap();
        std::fs::write(&p, &buf).unwrap();
        assert_eq!(read_jsonl(&p).unwrap(), vec![d]);
        std::fs::write(&p, "{\"sequence\":\"s\",\"seq\":1,\"x\":1}\n").unwrap();
        let e = read_jsonl(&p).unwrap_err().to_string();
        assert!(e.contains("d.jsonl:1"), "{e}");
    }
}
