//! `drow eval --tracks` against TrackEval (the HOTA authors' evaluation code, `trackeval` on
//! PyPI, installed by scripts/setup.sh): two simulated sequences with identities, tracks made
//! from their ground truth with known faults (position noise, gross errors, missed frames, false
//! tracks, a wrong class, an identity switch, a track jumping between two people, tentative
//! tracks to be ignored), scored by `drow eval --tracks --export-frames` and by
//! `tests/python/trackeval_crosscheck.py` on the exported frames; every metric must agree.

use super::common::*;
use drow_core::dataset::{load_sequences, Class};
use drow_core::geometry::rphi_to_xy;
use drow_core::track::{TrackRecord, TrackState};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// A small deterministic generator (xorshift64*), uniform in [0, 1).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn record(sequence: &str, seq: u64, id: u64, [x, y]: [f64; 2], class: Class, state: TrackState) -> TrackRecord {
    let mut probs = [0.1, 0.05, 0.05, 0.05];
    probs[class as usize] = 0.8;
    TrackRecord { sequence: sequence.into(), seq, id, state, x, y, x_odom: x, y_odom: y, vx: 0.0, vy: 0.0, probs, score: 0.8, hits: 5, age_s: 1.0 }
}

/// What the faults did, to check that the sequence exercises them.
#[derive(Default, Debug)]
struct Faults {
    switched: usize,
    jumps: usize,
    missed: usize,
    gross: usize,
    false_tracks: usize,
    wrong_class: usize,
}

/// The ground truth of `data`'s sequences as tracks, with faults.
fn faulty_tracks(data: &Path) -> (Vec<TrackRecord>, Faults) {
    let sequences = load_sequences(&[data.to_path_buf()], None).unwrap();
    assert_eq!(sequences.len(), 2, "two simulated sequences");
    let (mut out, mut faults, mut rng) = (Vec::new(), Faults::default(), Rng(0x9e37_79b9_7f4a_7c15));
    for seq in &sequences {
        let ids = seq.identities().unwrap().expect("drow sim writes identities");
        // Per labelled frame: (class, identity, position).
        let frames: Vec<(u64, Vec<(Class, u64, [f64; 2])>)> = seq
            .labels
            .iter()
            .map(|(s, labels)| {
                let objects = Class::FOREGROUND
                    .into_iter()
                    .flat_map(|c| ids[s].of(c).iter().zip(labels.of(c)).map(move |(id, &(r, phi))| (c, *id, rphi_to_xy(r, phi).into())))
                    .collect();
                (*s, objects)
            })
            .collect();
        // The person seen longest switches identity half-way; the two persons seen together
        // longest share a track that jumps between them in the middle of their time together.
        let mut seen: BTreeMap<u64, Vec<usize>> = BTreeMap::new();
        let mut together: BTreeMap<(u64, u64), Vec<usize>> = BTreeMap::new();
        for (k, (_, objects)) in frames.iter().enumerate() {
            let persons: Vec<u64> = objects.iter().filter(|o| o.0 == Class::Person).map(|o| o.1).collect();
            for (i, a) in persons.iter().enumerate() {
                seen.entry(*a).or_default().push(k);
                for b in &persons[i + 1..] {
                    together.entry((*a.min(b), *a.max(b))).or_default().push(k);
                }
            }
        }
        let (&switcher, switch_frames) = seen.iter().max_by_key(|(_, f)| f.len()).expect("persons in the sequence");
        let switch_at = switch_frames[switch_frames.len() / 2];
        let (&(a, b), both) = together.iter().filter(|((a, b), _)| *a != switcher && *b != switcher).max_by_key(|(_, f)| f.len()).expect("two persons together");
        assert!(both.len() >= 10, "{}: persons {a} and {b} together in only {} frames", seq.name, both.len());
        let jumping: Vec<usize> = both[both.len() / 4..both.len() * 3 / 4].to_vec();
        let wheelchair = frames.iter().flat_map(|(_, o)| o.iter().filter(|o| o.0 == Class::Wheelchair).map(|o| o.1)).next();
        for (k, (s, objects)) in frames.iter().enumerate() {
            for &(class, id, xy) in objects {
                // Missed: 8% of frames at random, and a run of ten for the switching person.
                if rng.next() < 0.08 || (id == switcher && (switch_at.saturating_sub(20)..switch_at.saturating_sub(10)).contains(&k)) {
                    faults.missed += 1;
                    continue;
                }
                let mut track = 100 + id; // the same numbers in both sequences, on purpose
                if id == switcher && k >= switch_at {
                    track = 500 + id;
                    faults.switched += 1;
                }
                if let Ok(n) = jumping.binary_search(&k) {
                    if (n % 2 == 0 && id == a) || (n % 2 == 1 && id == b) {
                        track = 777;
                        faults.jumps += 1;
                    }
                }
                // Noise up to 0.15 m per axis; 5% gross errors of 0.6-0.9 m (beyond the radius).
                let mut p = [xy[0] + 0.3 * (rng.next() - 0.5), xy[1] + 0.3 * (rng.next() - 0.5)];
                if rng.next() < 0.05 {
                    let angle = std::f64::consts::TAU * rng.next();
                    let d = 0.6 + 0.3 * rng.next();
                    p = [xy[0] + d * angle.cos(), xy[1] + d * angle.sin()];
                    faults.gross += 1;
                }
                // A wheelchair taken for a person for a while.
                let mut shown = class;
                if Some(id) == wheelchair && k % 30 < 8 {
                    shown = Class::Person;
                    faults.wrong_class += 1;
                }
                out.push(record(&seq.name, *s, track, p, shown, TrackState::Confirmed));
                // Tentative tracks are not scored.
                if k % 5 == 0 {
                    out.push(record(&seq.name, *s, 3000 + id, xy, class, TrackState::Tentative));
                }
            }
            // A false track in empty space, and one shadowing a person at 0.8 m (similarity
            // 0.2 at radius 0.5: a match for HOTA's lowest alphas only).
            if (10..40).contains(&k) {
                out.push(record(&seq.name, *s, 900, [6.0, 6.0 + 0.01 * k as f64], Class::Person, TrackState::Confirmed));
                faults.false_tracks += 1;
            }
            if let Some(&(_, _, xy)) = objects.iter().find(|o| o.1 == a).filter(|_| k % 3 == 0) {
                out.push(record(&seq.name, *s, 901, [xy[0] + 0.8, xy[1]], Class::Person, TrackState::Confirmed));
                faults.false_tracks += 1;
            }
        }
    }
    (out, faults)
}

fn python() -> PathBuf {
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    assert!(python.exists(), "{} is missing: run scripts/setup.sh (it installs trackeval for this cross-check)", python.display());
    python
}

/// `drow`'s metric name, TrackEval's, and when `drow`'s may be undefined (`null`): only where
/// TrackEval divides by an empty count (`max(1, 0)`).
const PAIRS: [(&str, &str); 22] = [
    ("mota", "MOTA"),
    ("motp", "MOTP"),
    ("id_switches", "IDSW"),
    ("matches", "CLR_TP"),
    ("misses", "CLR_FN"),
    ("false_positives", "CLR_FP"),
    ("idf1", "IDF1"),
    ("idtp", "IDTP"),
    ("idfp", "IDFP"),
    ("idfn", "IDFN"),
    ("hota", "HOTA"),
    ("deta", "DetA"),
    ("assa", "AssA"),
    ("loca", "LocA"),
    ("detre", "DetRe"),
    ("detpr", "DetPr"),
    ("assre", "AssRe"),
    ("asspr", "AssPr"),
    ("hota_alpha", "HOTA_alpha"),
    ("deta_alpha", "DetA_alpha"),
    ("assa_alpha", "AssA_alpha"),
    ("loca_alpha", "LocA_alpha"),
];

fn agree(ours: &Value, theirs: &Value, undefined_ok: bool) -> bool {
    match (ours, theirs) {
        (Value::Array(a), Value::Array(b)) => a.len() == b.len() && a.iter().zip(b).all(|(x, y)| agree(x, y, undefined_ok)),
        (Value::Null, _) => undefined_ok,
        (a, b) => match (a.as_f64(), b.as_f64()) {
            (Some(x), Some(y)) => (x - y).abs() <= 1e-6,
            _ => false,
        },
    }
}

#[test]
fn tracking_metrics_agree_with_trackeval() {
    let python = python();
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("sim");
    drow_ok(&["sim", "--out", data.to_str().unwrap(), "--sequences", "2", "--frames", "150", "--seed", "6", "--label-every", "1"]);
    let (records, faults) = faulty_tracks(&data);
    let tracks = dir.path().join("tracks.jsonl");
    let lines: String = records.iter().map(|r| serde_json::to_string(r).unwrap() + "\n").collect();
    std::fs::write(&tracks, lines).unwrap();
    let (json, export, reference) = (dir.path().join("mot.json"), dir.path().join("frames.json"), dir.path().join("trackeval.json"));
    let table = drow_ok(&[
        "eval", "--data", data.to_str().unwrap(), "--tracks", tracks.to_str().unwrap(), "--radius", "0.5,0.3",
        "--json", json.to_str().unwrap(), "--export-frames", export.to_str().unwrap(),
    ]);
    println!("{table}");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/trackeval_crosscheck.py");
    let out = Command::new(&python).arg(&script).arg(&export).arg(&reference).output().expect("python runs");
    assert!(
        out.status.success(),
        "{} failed (run scripts/setup.sh to install trackeval): {}{}",
        script.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let ours: Vec<Value> = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let theirs: Value = serde_json::from_str(&std::fs::read_to_string(&reference).unwrap()).unwrap();
    let theirs = theirs["results"].as_array().unwrap();
    assert_eq!(ours.len(), 8, "2 radii x (3 classes + agnostic)");
    assert_eq!(theirs.len(), ours.len());
    let mut failures = Vec::new();
    for (o, t) in ours.iter().zip(theirs) {
        assert_eq!((&o["radius"], &o["class"]), (&t["radius"], &t["class"]));
        let (m, r) = (&o["metrics"], &t["metrics"]);
        let count = |k: &str| m[k].as_u64().unwrap();
        assert!(count("truths") > 0, "every class has truths in seed 6: {o}");
        for (mine, reference) in PAIRS {
            let undefined_ok = match mine {
                "mota" => count("truths") == 0,
                "motp" => count("matches") == 0,
                _ => count("truths") + count("tracks") == 0,
            };
            if !agree(&m[mine], &r[reference], undefined_ok) {
                failures.push(format!("{} {} m: {mine} {} but TrackEval's {reference} {}", o["class"], o["radius"], m[mine], r[reference]));
            }
        }
    }
    assert!(failures.is_empty(), "drow eval and TrackEval disagree:\n{}\n{table}", failures.join("\n"));

    // The faults are there and show (person and agnostic at 0.5 m).
    assert!(faults.switched > 10 && faults.jumps > 4 && faults.missed > 20 && faults.gross > 5 && faults.false_tracks > 30 && faults.wrong_class > 0, "{faults:?}");
    let at = |class: &str| &ours.iter().find(|o| o["class"] == class && o["radius"] == 0.5).unwrap()["metrics"];
    for class in ["person", "agnostic"] {
        let m = at(class);
        assert!(m["id_switches"].as_u64().unwrap() >= 6, "{class}: switches of two sequences: {m}");
        assert!(m["false_positives"].as_u64().unwrap() > 30 && m["misses"].as_u64().unwrap() > 20, "{class}: {m}");
        for k in ["mota", "idf1", "hota", "deta", "assa", "loca"] {
            let v = m[k].as_f64().unwrap();
            assert!(v > 0.3 && v < 0.97, "{class}: {k} {v} shows the faults: {m}");
        }
    }
    // The table: the columns other tests read stay where they were, HOTA and its parts after.
    let person: Vec<&str> = table.lines().find(|l| l.starts_with("person")).unwrap().split_whitespace().collect();
    assert_eq!(person.len(), 12, "{table}");
    assert_eq!(person[1].parse::<u64>().unwrap(), at("person")["truths"].as_u64().unwrap());
    let pct = |v: &Value| format!("{:.1}", 100.0 * v.as_f64().unwrap());
    assert_eq!((person[2], person[7]), (pct(&at("person")["mota"]).as_str(), pct(&at("person")["idf1"]).as_str()), "{table}");
    assert_eq!(person[8..12], [pct(&at("person")["hota"]), pct(&at("person")["deta"]), pct(&at("person")["assa"]), pct(&at("person")["loca"])], "{table}");
}
