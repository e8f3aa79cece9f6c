use rand::{Rng, SeedableRng};
use super::*;
use super::blur::{blur_full, Shape};

fn params() -> VotingParams {
    VotingParams::default()
}

/// A softmax-like vector with foreground mass `fg` on class `class` (1..=3).
fn probs(class: usize, fg: f32) -> [f32; 4] {
    let mut p = [1.0 - fg, 0.0, 0.0, 0.0];
    p[class] = fg;
    p
}

#[test]
fn empty_and_dropped_votes_give_nothing() {
    let mut v = Voter::new(params()).unwrap();
    assert!(v.vote(&[], &[]).unwrap().is_empty());
    // Below the threshold after weighting (0.003 * 0.457 < 0.0027).
    assert!(v.vote(&[probs(3, 0.003)], &[[0.0, 2.0]]).unwrap().is_empty());
    // Off the grid: behind the robot beyond y_min, right of x_max, far ahead.
    let off = [[0.0, -5.5], [15.2, 2.0], [0.0, 40.0]];
    assert!(v.vote(&[probs(3, 0.9); 3], &off).unwrap().is_empty());
}

#[test]
fn a_single_vote_is_its_own_detection() {
    let mut v = Voter::new(params()).unwrap();
    let d = v.vote(&[[0.2, 0.1, 0.2, 0.5]], &[[1.234, 3.21]]).unwrap();
    assert_eq!(d.len(), 1);
    let w = params().class_weights;
    assert!((d[0].x - 1.234).abs() < 1e-12 && (d[0].y - 3.21).abs() < 1e-12);
    let expect = [0.2, 0.1 * w[0], 0.2 * w[1], 0.5 * w[2]];
    for (a, b) in d[0].probs.iter().zip(expect) {
        assert!((a - b).abs() < 1e-6, "{:?}", d[0].probs);
    }
    assert_eq!(d[0].votes, 1);
}

#[test]
fn vote_support_moves_the_foreground_of_thin_detections_to_the_background() {
    // A post seen by 2 beams with p(person) 0.8 and a person seen by 12 beams with 0.6.
    let mut xy = vec![[-2.0, 3.0]; 2];
    xy.extend(std::iter::repeat_n([2.0, 3.0], 12));
    let mut pr = vec![probs(3, 0.8); 2];
    pr.extend(std::iter::repeat_n(probs(3, 0.6), 12));
    let plain = Voter::new(params()).unwrap().vote(&pr, &xy).unwrap();
    let supported = Voter::new(VotingParams { support_votes: 4.0, ..params() }).unwrap().vote(&pr, &xy).unwrap();
    assert_eq!(plain.len(), 2);
    assert_eq!(supported.len(), 2);
    // The paper's plain mean ranks the post first; the support, the person.
    assert!(plain[0].probs[3] > plain[1].probs[3]);
    assert!(supported[0].probs[3] < supported[1].probs[3]);
    for (p, s) in plain.iter().zip(&supported) {
        let keep = p.votes as f64 / (p.votes as f64 + 4.0);
        assert!((s.probs[3] - p.probs[3] * keep).abs() < 1e-12, "{s:?} vs {p:?}");
        let (total_p, total_s): (f64, f64) = (p.probs.iter().sum(), s.probs.iter().sum());
        assert!((total_p - total_s).abs() < 1e-12, "no mass is lost: {total_p} vs {total_s}");
        assert_eq!((s.x, s.y, s.votes), (p.x, p.y, p.votes));
    }
    let bad = VotingParams { support_votes: f64::NAN, ..params() };
    assert!(Voter::new(bad).err().unwrap().to_string().contains("support_votes"));
}

#[test]
fn truncation_toward_zero_keeps_votes_just_below_the_minimum() {
    let mut v = Voter::new(params()).unwrap();
    // Half a cell left of x_min truncates to cell 0: still voted, as in the reference.
    let bin = params().bin_size;
    let d = v.vote(&[probs(3, 0.9)], &[[-15.0 - bin / 2.0, 0.0]]).unwrap();
    assert_eq!(d.len(), 1);
    // One and a half cells left is outside.
    assert!(v.vote(&[probs(3, 0.9)], &[[-15.0 - 1.5 * bin, 0.0]]).unwrap().is_empty());
}

#[test]
fn clusters_become_detections_in_grid_order_with_mean_votes() {
    let mut v = Voter::new(params()).unwrap();
    let mut xy = Vec::new();
    let mut pr = Vec::new();
    // Person at (2, 5), walker at (-3, 1); listed person first, expected walker first (x major).
    for k in 0..10 {
        let e = (k as f64 - 4.5) * 0.01;
        xy.push([2.0 + e, 5.0 - e]);
        pr.push(probs(3, 0.8));
        xy.push([-3.0 - e, 1.0 + e]);
        pr.push(probs(2, 0.9));
    }
    let d = v.vote(&pr, &xy).unwrap();
    assert_eq!(d.len(), 2, "{d:?}");
    assert!((d[0].x + 3.0).abs() < 1e-9 && (d[0].y - 1.0).abs() < 1e-9 && d[0].votes == 10);
    assert!((d[1].x - 2.0).abs() < 1e-9 && (d[1].y - 5.0).abs() < 1e-9 && d[1].votes == 10);
    assert!(d[0].probs[2] > 0.0 && d[0].probs[3] == 0.0);
    assert!(d[1].probs[3] > 0.0 && d[1].probs[2] == 0.0);
}

#[test]
fn votes_beyond_the_collect_radius_do_not_join() {
    let mut p = params();
    p.vote_collect_radius = 0.15;
    let mut v = Voter::new(p).unwrap();
    // A strong cluster and one weak vote 0.2 m away, too close to form its own maximum.
    let mut xy = vec![[0.0, 4.0]; 20];
    let mut pr = vec![probs(3, 0.9); 20];
    xy.push([0.2, 4.0]);
    pr.push(probs(3, 0.01));
    let d = v.vote(&pr, &xy).unwrap();
    assert_eq!(d.len(), 1, "{d:?}");
    assert_eq!(d[0].votes, 20);
}

#[test]
fn sparse_blur_equals_whole_grid_blur() {
    let mut v = Voter::new(params()).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let (nx, ny) = v.grid_shape();
    for round in 0..3 {
        let mut xy = Vec::new();
        let mut pr = Vec::new();
        for _ in 0..400 {
            // Spread over the grid and its borders, some off it.
            xy.push([rng.random_range(-15.2..15.2), rng.random_range(-5.2..15.2)]);
            pr.push(probs(1 + rng.random_range(0..3), rng.random_range(0.0..1.0)));
        }
        // Corners exactly.
        xy.extend([[-15.0, -5.0], [14.99, 14.99], [-15.0, 14.99], [14.99, -5.0]]);
        pr.extend([probs(3, 0.7); 4]);
        v.collect_votes(&pr, &xy).unwrap();
        v.plan_spans();
        for vote in &v.votes {
            v.grid[vote.cell as usize] += vote.foreground;
        }
        let dense = blur_full(&v.grid, Shape { nx, ny }, &v.kernel).unwrap();
        blur_rows(&v.grid, &mut v.rows_blurred, v.shape, &v.row_spans, &v.kernel, &mut v.scratch);
        blur_columns(&v.rows_blurred, &mut v.blurred, v.shape, &v.spans, &v.kernel);
        assert!(v.blurred == dense, "round {round}: sparse blur differs from the whole-grid blur");
        // Leave the voter clean for the next round.
        v.grid.fill(0.0);
        v.rows_blurred.fill(0.0);
        v.blurred.fill(0.0);
    }
}

#[test]
fn buffers_are_clean_between_scans() {
    let mut v = Voter::new(params()).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let xy: Vec<[f64; 2]> = (0..450).map(|_| [rng.random_range(-10.0..10.0), rng.random_range(0.0..10.0)]).collect();
    let pr: Vec<[f32; 4]> = (0..450).map(|_| probs(3, rng.random_range(0.0..1.0))).collect();
    let first = v.vote(&pr, &xy).unwrap();
    assert!(!first.is_empty());
    assert!(v.grid.iter().chain(&v.rows_blurred).chain(&v.blurred).all(|&c| c == 0.0));
    let _ = v.vote(&pr[..100], &xy[..100]).unwrap();
    assert_eq!(v.vote(&pr, &xy).unwrap(), first);
}

#[test]
fn bad_input_is_an_error_naming_the_beam() {
    let mut v = Voter::new(params()).unwrap();
    let e = v.vote(&[probs(3, 0.5); 2], &[[0.0, 1.0]]).unwrap_err().to_string();
    assert!(e.contains("2 probability vectors but 1"), "{e}");
    let e = v.vote(&[probs(3, 0.5), [f32::NAN, 0.0, 0.0, 0.0]], &[[0.0, 1.0]; 2]).unwrap_err().to_string();
    assert!(e.contains("beam 1"), "{e}");
    let e = v.vote(&[probs(3, 0.5)], &[[f64::INFINITY, 1.0]]).unwrap_err().to_string();
    assert!(e.contains("beam 0") && e.contains("non-finite"), "{e}");
    let mut p = params();
    p.blur_win = 4;
    assert!(Voter::new(p).is_err());
}

#[test]
fn split_voting_suppresses_cross_class_duplicates() {
    let mut p = params();
    p.mode = VotingMode::Split;
    let mut v = Voter::new(p).unwrap();
    // Person-ish votes with some walker mass at (0, 3): two class grids peak there; a lone
    // wheelchair far away.
    let mut xy = vec![[0.0, 3.0]; 10];
    let mut pr = vec![[0.1, 0.0, 0.3, 0.6]; 10];
    xy.extend([[5.0, 8.0]; 5]);
    pr.extend([probs(1, 0.9); 5]);
    let d = v.vote(&pr, &xy).unwrap();
    assert_eq!(d.len(), 2, "{d:?}");
    // Candidate order is by class: the wheelchair first, then the person (the walker
    // candidate at the same place is weaker: 0.3 * 0.328 < 0.6 * 0.458).
    assert!((d[0].x - 5.0).abs() < 1e-9 && d[0].probs[1] > 0.0);
    assert!(d[1].x.abs() < 1e-9 && d[1].probs[3] > d[1].probs[2] && d[1].votes == 10);

    let det = |x: f64, score: f64, class| SplitCandidate {
        detection: VoteDetection { x, y: 0.0, probs: [0.0; 4], votes: 1 },
        class,
        score,
    };
    let cands = [det(0.0, 0.5, Class::Walker), det(0.15, 0.7, Class::Person), det(0.3, 0.6, Class::Wheelchair), det(0.2, 0.7, Class::Person)];
    let (mut order, mut keep) = (Vec::new(), Vec::new());
    suppress_duplicates(&cands, 0.2, &mut order, &mut keep);
    // Person at 0.15 (first of the two 0.7s) keeps; suppresses 0.0, 0.2 and 0.3 (all within 0.2 m).
    assert_eq!(keep, vec![false, true, false, false]);
    suppress_duplicates(&cands, 0.1, &mut order, &mut keep);
    assert_eq!(keep, vec![true, true, true, false]);
}
