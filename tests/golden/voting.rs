//! Golden: joint voting and the offsets-to-votes helper (see ../shared/golden/README.md,
//! "Joint voting").

use crate::common::{golden_dir, leigh_dir};
use drow_core::dataset::Sequence;
use drow_core::voting::{window_votes_to_xy, VoteDetection, Voter, VotingParams};
use std::path::Path;

struct Golden {
    params: VotingParams,
    frames: Vec<usize>,
    probas: Vec<[f32; 4]>,
    offsets: Vec<[f32; 2]>,
    xy: Vec<[f64; 2]>,
    beams: usize,
    /// Per frame: `[x, y, [p_bg, p_wc, p_wa, p_wp]]`.
    detections: Vec<Vec<(f64, f64, [f64; 4])>>,
}

fn load(dir: &Path) -> Golden {
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("leigh_pos1_voting.json")).unwrap()).unwrap();
    let params = VotingParams::from_json(&json["params"].to_string(), "leigh_pos1_voting.json").unwrap();
    let frames = json["frames"].as_array().unwrap().iter().map(|f| f.as_u64().unwrap() as usize).collect();
    let detections = json["detections"]
        .as_array()
        .unwrap()
        .iter()
        .map(|frame| {
            frame
                .as_array()
                .unwrap()
                .iter()
                .map(|d| {
                    let p: Vec<f64> = d[2].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
                    (d[0].as_f64().unwrap(), d[1].as_f64().unwrap(), [p[0], p[1], p[2], p[3]])
                })
                .collect()
        })
        .collect();
    let probas = drow_io::npy::read(dir.join("leigh_pos1_vote_probas.npy")).unwrap();
    let offsets = drow_io::npy::read(dir.join("leigh_pos1_vote_offsets.npy")).unwrap();
    let xy = drow_io::npy::read(dir.join("leigh_pos1_vote_xy.npy")).unwrap();
    assert_eq!(probas.shape[..2], xy.shape[..2]);
    Golden {
        params,
        frames,
        beams: probas.shape[1],
        probas: probas.data.chunks_exact(4).map(|c| [c[0] as f32, c[1] as f32, c[2] as f32, c[3] as f32]).collect(),
        offsets: offsets.data.chunks_exact(2).map(|c| [c[0] as f32, c[1] as f32]).collect(),
        xy: xy.data.chunks_exact(2).map(|c| [c[0], c[1]]).collect(),
        detections,
    }
}

/// Asserts set, order and values; returns the largest position and probability deviations.
fn assert_frame_matches(frame: usize, got: &[VoteDetection], want: &[(f64, f64, [f64; 4])]) -> (f64, f64) {
    let mut worst = (0f64, 0f64);
    assert_eq!(got.len(), want.len(), "frame {frame}: {} detections, golden {}", got.len(), want.len());
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g.x - w.0).abs() < 1e-3 && (g.y - w.1).abs() < 1e-3,
            "frame {frame} detection {k}: ({}, {}) vs golden ({}, {})",
            g.x,
            g.y,
            w.0,
            w.1
        );
        for c in 0..4 {
            assert!((g.probs[c] - w.2[c]).abs() < 1e-4, "frame {frame} detection {k}: probs {:?} vs golden {:?}", g.probs, w.2);
            worst.1 = worst.1.max((g.probs[c] - w.2[c]).abs());
        }
        worst.0 = worst.0.max((g.x - w.0).abs()).max((g.y - w.1).abs());
    }
    worst
}

#[test]
fn golden_params_are_the_defaults() {
    let Some(dir) = golden_dir("golden_params_are_the_defaults") else { return };
    assert_eq!(load(&dir).params, VotingParams::default());
}

#[test]
fn joint_voting_matches_reference() {
    let Some(dir) = golden_dir("joint_voting_matches_reference") else { return };
    let g = load(&dir);
    let mut voter = Voter::new(g.params.clone()).unwrap();
    let n = g.beams;
    let mut total = 0;
    let mut worst = (0f64, 0f64);
    for (i, want) in g.detections.iter().enumerate() {
        let got = voter.vote(&g.probas[i * n..(i + 1) * n], &g.xy[i * n..(i + 1) * n]).unwrap();
        let w = assert_frame_matches(g.frames[i], &got, want);
        worst = (worst.0.max(w.0), worst.1.max(w.1));
        total += got.len();
    }
    assert_eq!(total, g.detections.iter().map(Vec::len).sum::<usize>());
    eprintln!("joint voting: {total} detections match; worst deviation {:.1e} m, {:.1e} in probability", worst.0, worst.1);
}

#[test]
fn window_votes_to_xy_matches_reference() {
    let Some(dir) = golden_dir("window_votes_to_xy_matches_reference") else { return };
    let Some(leigh) = leigh_dir("window_votes_to_xy_matches_reference") else { return };
    let g = load(&dir);
    let seq = Sequence::load(leigh.join("leigh_pos1"), None).unwrap();
    assert_eq!(seq.sensor.n_beams, g.beams);
    let n = g.beams;
    let mut xy = Vec::new();
    let mut voter = Voter::new(g.params.clone()).unwrap();
    for (i, &row) in g.frames.iter().enumerate() {
        window_votes_to_xy(&seq.scans[row].ranges, &seq.sensor, &g.offsets[i * n..(i + 1) * n], &mut xy).unwrap();
        for (b, (ours, theirs)) in xy.iter().zip(&g.xy[i * n..(i + 1) * n]).enumerate() {
            let tol = 1e-4 * (1.0 + theirs[0].abs().max(theirs[1].abs()));
            assert!(
                (ours[0] - theirs[0]).abs() < tol && (ours[1] - theirs[1]).abs() < tol,
                "frame {row} beam {b}: {ours:?} vs golden {theirs:?}"
            );
        }
        // And the whole chain, scan + offsets -> detections, gives the reference detections.
        let got = voter.vote(&g.probas[i * n..(i + 1) * n], &xy).unwrap();
        assert_frame_matches(row, &got, &g.detections[i]);
    }
}
