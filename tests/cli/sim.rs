//! `drow sim`, `drow sim --stats` and `drow render`, end to end on small datasets.

use crate::common::{drow, drow_ok, leigh_dir};
use drow_core::dataset::{load_sequences, Class, Sequence};
use drow_core::geometry::rphi_to_xy;
use drow_core::sensor::is_no_return;
use std::path::Path;

/// `drow sim --out OUT --sequences N --frames M --seed 5 EXTRA...`.
fn sim(out: &Path, sequences: usize, frames: usize, extra: &[&str]) -> String {
    let (out, n, m) = (out.to_str().unwrap(), sequences.to_string(), frames.to_string());
    let mut args = vec!["sim", "--out", out, "--sequences", &n, "--frames", &m, "--seed", "5"];
    args.extend_from_slice(extra);
    drow_ok(&args)
}

/// Returns of `seq` at `row` within `radius` of the polar label `(r, phi)`.
fn returns_near(seq: &Sequence, row: usize, (r, phi): (f64, f64), radius: f64) -> usize {
    let (lx, ly) = rphi_to_xy(r, phi);
    seq.scans[row]
        .ranges
        .iter()
        .enumerate()
        .filter(|(_, r)| !is_no_return(**r))
        .filter(|(i, r)| {
            let (x, y) = rphi_to_xy(**r as f64, seq.sensor.beam_angle(*i));
            (x - lx).hypot(y - ly) <= radius
        })
        .count()
}

#[test]
fn same_arguments_give_byte_identical_files() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    sim(a.path(), 3, 120, &["--profile", "mix"]);
    sim(b.path(), 3, 120, &["--profile", "mix"]);
    let mut names: Vec<_> = std::fs::read_dir(a.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    names.sort();
    assert_eq!(names.len(), 3 * 8, "csv wp wc wa odom2 sensor.json sim.json ids.jsonl per sequence: {names:?}");
    for n in &names {
        assert_eq!(std::fs::read(a.path().join(n)).unwrap(), std::fs::read(b.path().join(n)).unwrap(), "{n:?} differs");
    }
}

#[test]
fn labels_follow_the_drow_semantics() {
    let dir = tempfile::tempdir().unwrap();
    sim(dir.path(), 3, 200, &["--label-every", "2"]);
    let seqs = load_sequences(&[dir.path().to_path_buf()], None).unwrap();
    let mut counts = [0usize; 4];
    for seq in &seqs {
        assert_eq!(seq.labels.len(), 100, "--label-every 2 labels half of 200 frames");
        for row in seq.labelled_rows() {
            let labels = seq.labels_at(row).unwrap();
            for (class, p) in labels.iter() {
                counts[class.index()] += 1;
                let radius = drow_core::targets::ClassRadii::default().of(class);
                let n = returns_near(seq, row, p, radius);
                assert!(n >= 2, "{} row {row}: {class:?} at {p:?} has {n} returns within {radius} m", seq.name);
            }
            for &p in &labels.persons {
                assert!(returns_near(seq, row, p, 0.35) >= 2, "{} row {row}: person {p:?}", seq.name);
            }
            let xy = |v: &[(f64, f64)]| v.iter().map(|&(r, phi)| rphi_to_xy(r, phi)).collect::<Vec<_>>();
            let persons = xy(&labels.persons);
            for (wx, wy) in xy(&labels.walkers) {
                assert!(persons.iter().any(|(x, y)| (x - wx).hypot(y - wy) < 1.2), "{} row {row}: walker without its user", seq.name);
            }
            for (cx, cy) in xy(&labels.wheelchairs) {
                assert!(persons.iter().all(|(x, y)| (x - cx).hypot(y - cy) > 0.5), "{} row {row}: wheelchair sitter labelled as person", seq.name);
            }
        }
    }
    assert!(counts[Class::Person.index()] > 100, "{counts:?}");
}

#[test]
fn default_protocol_labels_five_percent_and_loads() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    drow_ok(&["sim", "--out", out, "--sequences", "1", "--frames", "800", "--seed", "2", "--profile", "hokuyo-leigh"]);
    let seqs = load_sequences(&[dir.path().to_path_buf()], None).unwrap();
    let s = &seqs[0];
    assert_eq!((s.scans.len(), s.labels.len()), (800, 40));
    assert_eq!(s.sensor.n_beams, 768);
    assert!(s.labels.keys().all(|k| (k / 100) % 4 == 0 && k % 5 == 0));
    assert_eq!(s.odom.as_ref().unwrap().len(), 800);
    assert!(s.scans.iter().flat_map(|x| &x.ranges).all(|r| r.is_finite() && *r > 0.0 && *r <= 29.96));
}

#[test]
fn split_writes_disjoint_worlds_and_stats_table() {
    let dir = tempfile::tempdir().unwrap();
    sim(dir.path(), 5, 100, &["--split"]);
    let mut seeds = Vec::new();
    for split in ["train", "val", "test"] {
        let d = dir.path().join(split);
        let csvs: Vec<_> = std::fs::read_dir(&d).unwrap().filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "csv")).collect();
        assert!(!csvs.is_empty(), "{split} is empty");
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.to_string_lossy().ends_with(".sim.json") {
                let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
                assert_eq!(v["split"], split);
                seeds.push(v["world_seed"].as_u64().unwrap());
            }
        }
    }
    let n = seeds.len();
    seeds.sort_unstable();
    seeds.dedup();
    assert_eq!((n, seeds.len()), (5, 5), "one world per sequence, none shared between splits");

    let table = drow_ok(&["sim", "--stats", dir.path().to_str().unwrap()]);
    for word in ["train", "val", "test", "total", "persons", "0-1", "14-15", "wheelchair"] {
        assert!(table.contains(word), "missing {word}:\n{table}");
    }
    let total = table.lines().find(|l| l.starts_with("total")).unwrap();
    let cols: Vec<&str> = total.split_whitespace().collect();
    assert_eq!(&cols[1..3], &["5", "500"], "{total}");
}

#[test]
fn render_draws_simulated_and_real_frames() {
    let dir = tempfile::tempdir().unwrap();
    sim(dir.path(), 1, 20, &[]);
    let prefix = dir.path().join("care-home-aisle_s5_000_sick-s300");
    let png = dir.path().join("f.png");
    let dets = dir.path().join("d.jsonl");
    std::fs::write(&dets, "{\"sequence\":\"care-home-aisle_s5_000_sick-s300\",\"seq\":5,\"x\":0.5,\"y\":2.0,\"probs\":[0.1,0.1,0.1,0.7]}\n").unwrap();
    drow_ok(&["render", "--data", prefix.to_str().unwrap(), "--frame", "5", "--out", png.to_str().unwrap(), "--detections", dets.to_str().unwrap()]);
    assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");

    let bad = drow(&["render", "--data", prefix.to_str().unwrap(), "--frame", "9999", "--out", png.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && err.contains("frame 9999") && err.lines().count() == 1, "{err}");

    if let Some(leigh) = leigh_dir("render_draws_simulated_and_real_frames") {
        let real = dir.path().join("real.png");
        drow_ok(&["render", "--data", leigh.join("leigh_pos1").to_str().unwrap(), "--frame", "150", "--out", real.to_str().unwrap()]);
        assert_eq!(&std::fs::read(&real).unwrap()[1..4], b"PNG");
    }
}

#[test]
fn render_draws_tracks_and_writes_an_animated_gif_at_the_recordings_pace() {
    use drow_core::track::{TrackRecord, TrackState};
    let dir = tempfile::tempdir().unwrap();
    sim(dir.path(), 1, 20, &[]);
    let name = "care-home-aisle_s5_000_sick-s300";
    let prefix = dir.path().join(name);
    let seq = Sequence::load(&prefix, None).unwrap();
    let p = |f: &Path| f.to_str().unwrap().to_string();
    // One person walking right at 1 m/s, tracked from row 2 on, confirmed from row 4.
    let tracks: Vec<TrackRecord> = (2..20)
        .map(|row| {
            let x = -1.0 + 0.08 * row as f64;
            TrackRecord {
                sequence: name.into(),
                seq: seq.scans[row].seq,
                id: 7,
                state: if row >= 4 { TrackState::Confirmed } else { TrackState::Tentative },
                x,
                y: 2.0,
                x_odom: 2.0,
                y_odom: -x,
                vx: 0.0,
                vy: -1.0,
                probs: [0.1, 0.0, 0.0, 0.9],
                score: 0.8,
                hits: row as u32,
                age_s: 0.08 * row as f64,
            }
        })
        .collect();
    let track_file = dir.path().join("tracks.jsonl");
    let lines: Vec<String> = tracks.iter().map(|t| serde_json::to_string(t).unwrap()).collect();
    std::fs::write(&track_file, lines.join("\n") + "\n").unwrap();
    let dets = dir.path().join("d.jsonl");
    std::fs::write(&dets, format!("{{\"sequence\":\"{name}\",\"seq\":{},\"x\":0.5,\"y\":2.0,\"probs\":[0.1,0.1,0.1,0.7]}}\n", seq.scans[5].seq)).unwrap();

    let png = dir.path().join("f.png");
    drow_ok(&["render", "--data", &p(&prefix), "--frame", "5", "--out", &p(&png), "--tracks", &p(&track_file), "--detections", &p(&dets)]);
    assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");

    let gif = dir.path().join("a.gif");
    let out = drow_ok(&[
        "render", "--data", &p(&prefix), "--frames", "3..15", "--gif", &p(&gif), "--tracks", &p(&track_file), "--tentative",
        "--detections", &p(&dets), "--size", "400", "300",
    ]);
    assert!(out.contains("12 frames"), "{out}");
    let summary = drow_plot::render::read_gif(&gif).unwrap();
    assert_eq!((summary.width, summary.height, summary.delays_cs.len()), (400, 300, 12));
    // Shown at the pace of the time stamps (the S300's 12.5 Hz: 8 cs a scan), without drift.
    let total: u32 = summary.delays_cs.iter().map(|&d| u32::from(d)).sum();
    let want = (seq.scans[15].time - seq.scans[3].time) * 100.0;
    assert!((f64::from(total) - want).abs() <= 1.0, "{:?}: {total} cs, the stamps {want} cs", summary.delays_cs);

    // Errors: one line, naming what and where.
    let bad_tracks = dir.path().join("bad_tracks.jsonl");
    std::fs::write(&bad_tracks, format!("{}\n{{\"sequence\":\"{name}\",\"seq\":3,\"id\":\"seven\"}}\n", lines[0])).unwrap();
    let other = dir.path().join("other.jsonl");
    std::fs::write(&other, lines[0].replace(name, "elsewhere") + "\n").unwrap();
    let prefix = p(&prefix);
    for (args, want) in [
        (vec!["--frame", "5", "--out", png.to_str().unwrap(), "--tracks", bad_tracks.to_str().unwrap()], vec!["bad_tracks.jsonl:2", "track"]),
        (vec!["--frames", "3..15", "--gif", gif.to_str().unwrap(), "--tracks", bad_tracks.to_str().unwrap()], vec!["bad_tracks.jsonl:2"]),
        (vec!["--frame", "5", "--out", png.to_str().unwrap(), "--tracks", "/nonexistent/t.jsonl"], vec!["/nonexistent/t.jsonl"]),
        (vec!["--frame", "5", "--out", png.to_str().unwrap(), "--tracks", other.to_str().unwrap()], vec!["other.jsonl", "'elsewhere'"]),
        (vec!["--frames", "10..40", "--gif", gif.to_str().unwrap()], vec!["10..40", "20 scans"]),
        (vec!["--frames", "15..3", "--gif", gif.to_str().unwrap()], vec!["15..3", "empty range"]),
        (vec!["--frames", "a..9", "--gif", gif.to_str().unwrap()], vec!["'a'"]),
        (vec!["--frames", "3..9", "--gif", "/nonexistent/dir/a.gif"], vec!["/nonexistent/dir/a.gif"]),
        (vec!["--frames", "3..9"], vec!["--gif"]),
        (vec!["--frame", "5", "--gif", gif.to_str().unwrap()], vec!["--frame"]),
    ] {
        let mut all = vec!["render", "--data", prefix.as_str()];
        all.extend_from_slice(&args);
        let o = drow(&all);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && want.iter().all(|w| err.contains(w)), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    // Runtime errors are one line (clap's usage errors say more).
    let o = drow(&["render", "--data", &prefix, "--frame", "5", "--out", png.to_str().unwrap(), "--tracks", bad_tracks.to_str().unwrap()]);
    assert_eq!(String::from_utf8_lossy(&o.stderr).trim().lines().count(), 1);
}

#[test]
fn bad_arguments_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    for (args, want) in [
        (vec!["sim", "--out", out, "--profile", "lidar9000"], "lidar9000"),
        (vec!["sim", "--out", out, "--world", "moon"], "moon"),
        (vec!["sim", "--out", out, "--split", "--sequences", "2"], "at least 3"),
        (vec!["sim", "--out", out, "--label-every", "0"], "label-every"),
        (vec!["sim", "--stats", "/nonexistent/data"], "/nonexistent/data"),
    ] {
        let o = drow(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(want), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
    }
    let world = dir.path().join("w.toml");
    std::fs::write(&world, "width_m = [3.0, 1.0]\n").unwrap();
    let o = drow(&["sim", "--out", out, "--world", world.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("w.toml") && err.contains("width_m"), "{err}");
}
