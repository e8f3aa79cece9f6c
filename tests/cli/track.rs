//! `drow track` end to end: a simulated recording with a labelled person in every frame, its
//! labels written as detections of every frame, tracked; the tracks read back, and the confirmed
//! ones scored by `drow eval` as detections.

use super::common::*;
use drow_core::dataset::load_sequences;
use drow_core::detections::{write_jsonl, Detection};
use drow_core::geometry::rphi_to_xy;
use drow_core::track::{TrackRecord, TrackState};

#[test]
fn labels_as_detections_give_stable_tracks_that_drow_eval_scores() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("sim");
    drow_ok(&["sim", "--out", data.to_str().unwrap(), "--sequences", "1", "--frames", "120", "--seed", "4", "--label-every", "1"]);
    let seq = &load_sequences(std::slice::from_ref(&data), None).unwrap()[0];
    let mut dets = Vec::new();
    for scan in &seq.scans {
        for &(r, phi) in seq.labels.get(&scan.seq).map_or(&[][..], |l| &l.persons) {
            let (x, y) = rphi_to_xy(r, phi);
            dets.push(Detection { sequence: seq.name.clone(), seq: scan.seq, x, y, probs: [0.1, 0.0, 0.0, 0.9], votes: None });
        }
    }
    assert!(dets.len() > 60, "the simulated care home has people: {} detections", dets.len());
    let det_path = dir.path().join("dets.jsonl");
    write_jsonl(std::fs::File::create(&det_path).unwrap(), &dets).unwrap();
    let (tracks, as_dets) = (dir.path().join("tracks.jsonl"), dir.path().join("track-dets.jsonl"));
    drow_ok(&["track", "--detections", det_path.to_str().unwrap(), "--data", data.to_str().unwrap(), "--out", tracks.to_str().unwrap(), "--as-detections", as_dets.to_str().unwrap()]);

    let records: Vec<TrackRecord> = std::fs::read_to_string(&tracks).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let confirmed: Vec<&TrackRecord> = records.iter().filter(|r| r.state == TrackState::Confirmed).collect();
    assert!(!confirmed.is_empty(), "labels of every frame make confirmed tracks");
    // Exact positions every frame: far fewer identities than detections.
    let ids: std::collections::BTreeSet<u64> = records.iter().map(|r| r.id).collect();
    assert!(ids.len() * 5 < dets.len(), "{} identities for {} detections", ids.len(), dets.len());
    let eval = drow_ok(&["eval", "--data", data.to_str().unwrap(), "--detections", as_dets.to_str().unwrap()]);
    assert!(eval.contains("person"), "{eval}");

    // The tracks against the simulator's identities: CLEAR-MOT and IDF1.
    let mot = drow_ok(&["eval", "--data", data.to_str().unwrap(), "--tracks", tracks.to_str().unwrap()]);
    let person: Vec<&str> = mot.lines().find(|l| l.starts_with("person")).expect("a person row").split_whitespace().collect();
    assert_eq!(person[1].parse::<usize>().unwrap(), dets.len(), "every person label is a truth: {mot}");
    let (mota, idf1): (f64, f64) = (person[2].parse().unwrap(), person[7].parse().unwrap());
    assert!(mota > 0.0 && idf1 > 0.0, "tracks of exact labels beat none: {mot}");
    // --min-score above every track's score leaves nothing: no false positives, every truth missed.
    let none = drow_ok(&["eval", "--data", data.to_str().unwrap(), "--tracks", tracks.to_str().unwrap(), "--min-score", "1"]);
    let person: Vec<&str> = none.lines().find(|l| l.starts_with("person")).expect("a person row").split_whitespace().collect();
    assert_eq!((person[5], person[6].parse::<usize>().unwrap()), ("0", dets.len()), "{none}");
    std::fs::remove_file(data.join(format!("{}.ids.jsonl", seq.name))).unwrap();
    let out = drow(&["eval", "--data", data.to_str().unwrap(), "--tracks", tracks.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("no identities") && err.contains(&seq.name), "{err}");
}

#[test]
fn detections_of_a_sequence_not_given_are_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("sim");
    drow_ok(&["sim", "--out", data.to_str().unwrap(), "--sequences", "1", "--frames", "20", "--seed", "1"]);
    let det_path = dir.path().join("dets.jsonl");
    std::fs::write(&det_path, "{\"sequence\":\"elsewhere\",\"seq\":1,\"x\":0.0,\"y\":1.0,\"probs\":[0.1,0,0,0.9]}\n").unwrap();
    let out = drow(&["track", "--detections", det_path.to_str().unwrap(), "--data", data.to_str().unwrap(), "--out", dir.path().join("t.jsonl").to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("dets.jsonl") && err.contains("'elsewhere'") && err.trim().lines().count() == 1, "{err}");
}
