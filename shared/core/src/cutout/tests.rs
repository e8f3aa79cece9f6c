//! Unit tests of the cutouts on hand-made scans.

use crate::dataset::Scan;
use super::*;

/// `n` beams spaced exactly `inc_deg` apart.
fn sensor(n: usize, inc_deg: f64) -> SensorProfile {
    let mut s = SensorProfile::drow_s300();
    s.name = format!("test-{n}");
    s.n_beams = n;
    s.fov_deg = inc_deg * (n - 1) as f64;
    s
}

fn cut(params: &CutoutParams, sensor: &SensorProfile, scans: &[&[f32]], headings: &[f64]) -> Vec<f32> {
    let mut b = CutoutBuilder::new(params, sensor).unwrap();
    let mut out = vec![f32::NAN; b.output_len()];
    b.build_into(scans, headings, &mut out).unwrap();
    out
}

/// The `samples` values of beam `i`, time step `t`.
fn window<'a>(out: &'a [f32], p: &CutoutParams, i: usize, t: usize) -> &'a [f32] {
    let s = p.samples;
    let at = (i * p.time_steps + t) * s;
    &out[at..at + s]
}

/// A scan with some structure: a wall with two legs in front of it.
fn room(n: usize, phase: f32) -> Vec<f32> {
    (0..n)
        .map(|i| {
            let x = i as f32 + phase;
            let leg = (x - n as f32 * 0.4).abs() < 3.0 || (x - n as f32 * 0.6).abs() < 2.0;
            if leg {
                1.5 + 0.05 * (x * 0.7).sin()
            } else {
                3.0 + 0.8 * (x * 0.05).sin()
            }
        })
        .collect()
}

#[test]
fn params_serialise_as_the_manifest_object() {
    let p = CutoutParams::default();
    assert_eq!(
        p.to_json(),
        r#"{"time_steps":1,"samples":48,"width_m":1.66,"depth_m":1.0,"pad_value":29.99,"variant":"fixed","odometry":"none"}"#
    );
    let q = CutoutParams { time_steps: 5, variant: Variant::Naive, odometry: Odometry::Rotation, ..p.clone() };
    let back: CutoutParams = serde_json::from_str(&q.to_json()).unwrap();
    assert_eq!(back, q);
    assert!(q.to_json().contains(r#""variant":"naive","odometry":"rotation""#));
    let e = serde_json::from_str::<CutoutParams>(r#"{"time_steps":5,"window":3}"#).unwrap_err().to_string();
    assert!(e.contains("window"), "{e}");
}

#[test]
fn shipped_config_is_the_paper_default() {
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/cutouts.toml"));
    assert_eq!(CutoutParams::load(path).unwrap(), CutoutParams::default());
}

#[test]
fn invalid_params_are_named() {
    for (p, field) in [
        (CutoutParams { time_steps: 0, ..Default::default() }, "time_steps"),
        (CutoutParams { samples: 0, ..Default::default() }, "samples"),
        (CutoutParams { width_m: -1.0, ..Default::default() }, "width_m"),
        (CutoutParams { depth_m: f64::NAN, ..Default::default() }, "depth_m"),
        (CutoutParams { pad_value: f32::INFINITY, ..Default::default() }, "pad_value"),
    ] {
        let e = CutoutBuilder::new(&p, &sensor(10, 1.0)).unwrap_err().to_string();
        assert!(e.contains(field), "{e}");
    }
    let e = CutoutParams::from_toml("time_steps = 0", Path::new("c.toml")).unwrap_err().to_string();
    assert!(e.contains("c.toml") && e.contains("time_steps"), "{e}");
}

/// Model metadata with `"samples": 2^62` passed validation and overflowed `len` in the
/// cutout builder (`fuzz/corpus/model_meta_json/review-cutout-samples-2e62.json`).
#[test]
fn absurd_sizes_are_refused_and_len_saturates() {
    let e = CutoutParams::from_toml("samples = 4611686018427387904", Path::new("c.toml")).unwrap_err().to_string();
    assert!(e.contains("samples") && e.contains("4096"), "{e}");
    let e = CutoutParams::from_toml("time_steps = 65", Path::new("c.toml")).unwrap_err().to_string();
    assert!(e.contains("time_steps"), "{e}");
    let p = CutoutParams { time_steps: MAX_TIME_STEPS, samples: MAX_SAMPLES, ..Default::default() };
    p.validate().unwrap();
    assert_eq!(CutoutParams { samples: 1 << 62, ..Default::default() }.len(450), usize::MAX);
}

#[test]
fn rounding_is_half_to_even() {
    // i = 10, half = 2.5: 7.5 -> 8 and 12.5 -> 12 (Python's round), not 13.
    assert_eq!(window_bounds(10, 2.5, 0.0), (8, 12));
    assert_eq!(window_bounds(11, 2.5, 0.0), (8, 14));
    // The shift is subtracted after the half-span: 10 - 1.25 - 0.25 = 8.5 -> 8.
    assert_eq!(window_bounds(10, 1.25, 0.25), (8, 11));
    assert_eq!(window_bounds(0, 3.2, 0.0), (-3, 3));
    for x in [-2.5, -1.5, -0.5, 0.5, 1.5, 2.5, 3.4999, -7.5000001, 1e15 + 0.5, 4e15 + 1.0, -0.0] {
        assert_eq!(round_half_even(x), x.round_ties_even(), "{x}");
    }
}

#[test]
fn a_window_at_the_scan_edge_reads_the_pad_value() {
    // Constant 2 m: half-span atan(0.83/2)/inc; with inc = 22.5/3.2 degrees it is 3.2 beams,
    // so beam 0 reads beams -3..=3, three pads then four returns (7 <= 48: linear).
    let s = sensor(40, 0.83f64.atan2(2.0).to_degrees() / 3.2);
    let scan = vec![2.0f32; 40];
    let p = CutoutParams::default();
    let out = cut(&p, &s, &[&scan], &[]);
    let left = window(&out, &p, 0, 0);
    let mut expect = vec![0.0f32; 48];
    resample::resample_like_opencv(&[29.99, 29.99, 29.99, 2.0, 2.0, 2.0, 2.0], &mut expect);
    for (o, e) in left.iter().zip(&expect) {
        assert_eq!(*o, e.clamp(1.0, 3.0) - 2.0);
    }
    // Pads are clamped to +depth; the scan side is at the centre range.
    assert_eq!(left[0], 1.0);
    assert_eq!(left[47], 0.0);
    // The last beam is the mirror image.
    let right = window(&out, &p, 39, 0);
    for (a, b) in left.iter().zip(right.iter().rev()) {
        assert!((a - b).abs() < 1e-5, "{left:?}\n{right:?}");
    }
    // In the middle every value is the centre range.
    assert!(window(&out, &p, 20, 0).iter().all(|v| *v == 0.0));
}

#[test]
fn both_resampling_branches_occur_and_stay_in_the_depth_band() {
    // 0.5 degree beams: at 1.5 m a window spans ~117 beams (area), at 3.8 m ~50, at 10 m ~19.
    let s = sensor(450, 0.5);
    let mut scan = room(450, 0.0);
    for r in &mut scan[300..340] {
        *r = 10.0;
    }
    let p = CutoutParams::default();
    let out = cut(&p, &s, &[&scan], &[]);
    // `clamp(r + 1) - r` is computed in f32 (as in the reference), so +-1 within rounding.
    assert!(out.iter().all(|v| v.abs() <= 1.0 + 1e-6));
    // Area averaging of the leg window: a cutout through the leg equals the explicit resample.
    for i in [180, 320, 5] {
        let r = scan[i];
        let (a, b) = window_bounds(i, half_span(0.83, r, s.angle_increment()), 0.0);
        let src: Vec<f32> = (a..=b).map(|j| scan.get(j as usize).copied().filter(|_| j >= 0).unwrap_or(29.99)).collect();
        let mut expect = vec![0.0f32; 48];
        resample::resample_like_opencv(&src, &mut expect);
        let got = window(&out, &p, i, 0);
        for (o, e) in got.iter().zip(&expect) {
            assert_eq!(*o, e.clamp(r - 1.0, r + 1.0) - r, "beam {i} (window {})", src.len());
        }
    }
}

#[test]
fn no_returns_are_normalised_and_centred_on_the_marker() {
    let s = sensor(100, 0.5);
    let mut scan = room(100, 0.0);
    scan[50] = f32::NAN;
    scan[51] = -1.0;
    scan[52] = f32::INFINITY;
    let mut marked = scan.clone();
    marked[50..53].fill(NO_RETURN);
    let p = CutoutParams::default();
    let a = cut(&p, &s, &[&scan], &[]);
    assert_eq!(a, cut(&p, &s, &[&marked], &[]));
    // A no-return beam is centred on 29.96: its own no-returns read 0.
    assert_eq!(window(&a, &p, 51, 0)[24], 0.0);
}

#[test]
fn fixed_temporal_cutouts_use_the_current_window() {
    let s = sensor(200, 0.5);
    let (old, now) = (room(200, 4.0), room(200, 0.0));
    let p = CutoutParams::temporal(2, Odometry::None);
    let out = cut(&p, &s, &[&old, &now], &[]);
    let single = cut(&CutoutParams::default(), &s, &[&now], &[]);
    for i in 0..200 {
        assert_eq!(window(&out, &p, i, 1), window(&single, &CutoutParams::default(), i, 0), "beam {i}");
    }
    // The past slice is cut at the current depth: a past scan identical to now gives the same.
    let same = cut(&p, &s, &[&now, &now], &[]);
    assert_eq!(window(&same, &p, 80, 0), window(&same, &p, 80, 1));
    assert_ne!(window(&out, &p, 80, 0), window(&out, &p, 80, 1));
}

#[test]
fn naive_cutouts_cut_each_scan_on_its_own() {
    let s = sensor(200, 0.5);
    let (old, now) = (room(200, 4.0), room(200, 0.0));
    let p = CutoutParams { time_steps: 2, variant: Variant::Naive, ..Default::default() };
    let out = cut(&p, &s, &[&old, &now], &[]);
    let one = CutoutParams::default();
    let (a, b) = (cut(&one, &s, &[&old], &[]), cut(&one, &s, &[&now], &[]));
    for i in 0..200 {
        assert_eq!(window(&out, &p, i, 0), window(&a, &one, i, 0));
        assert_eq!(window(&out, &p, i, 1), window(&b, &one, i, 0));
    }
}

#[test]
fn rotation_shifts_the_past_window_by_the_turn() {
    // The robot turned left by 7 beams since the past scan, so what beam i sees now, past beam
    // i + 7 saw: past[k] = now[k - 7], and dphi = phi_past - phi_now = -7 beams.
    let s = sensor(300, 0.5);
    let inc = s.angle_increment();
    let now = room(300, 0.0);
    let past: Vec<f32> = (0..300).map(|k| if k >= 7 { now[k - 7] } else { 29.96 }).collect();
    let p = CutoutParams::temporal(2, Odometry::Rotation);
    let (phi_now, phi_past) = (0.3, 0.3 - 7.0 * inc);
    let out = cut(&p, &s, &[&past, &now], &[phi_past, phi_now]);
    for i in 60..240 {
        let (a, b) = (window(&out, &p, i, 0), window(&out, &p, i, 1));
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() < 1e-6, "beam {i}: {a:?} vs {b:?}");
        }
    }
    // Without odometry the same scans do not line up.
    let p0 = CutoutParams::temporal(2, Odometry::None);
    let out0 = cut(&p0, &s, &[&past, &now], &[]);
    assert_ne!(window(&out0, &p0, 120, 0), window(&out0, &p0, 120, 1));
}

#[test]
fn a_turn_beyond_the_field_of_view_reads_only_padding() {
    let s = sensor(100, 0.5);
    let now = vec![8.0f32; 100];
    let p = CutoutParams::temporal(2, Odometry::Rotation);
    let out = cut(&p, &s, &[&now, &now], &[std::f64::consts::PI, 0.0]);
    for i in 0..100 {
        assert!(window(&out, &p, i, 0).iter().all(|v| *v == 1.0), "beam {i}: {:?}", window(&out, &p, i, 0));
    }
    // The current scan is unaffected (away from its edges, where the pads show).
    for i in 20..80 {
        assert!(window(&out, &p, i, 1).iter().all(|v| *v == 0.0), "beam {i}");
    }
}

#[test]
fn the_stream_repeats_the_first_scan_then_slides() {
    let s = sensor(120, 0.5);
    let scans: Vec<Vec<f32>> = (0..5).map(|k| room(120, k as f32 * 1.5)).collect();
    let headings = [0.0, 0.01, 0.03, 0.02, -0.05];
    let p = CutoutParams::temporal(3, Odometry::Rotation);
    let mut stream = TemporalCutouts::new(&p, &s).unwrap();
    let mut got = vec![0.0; stream.output_len()];
    assert!(stream.cutouts_into(&mut got).unwrap_err().to_string().contains("no scan"));
    for k in 0..5 {
        stream.push_and_cut(&scans[k], headings[k], &mut got).unwrap();
        let idx: Vec<usize> = (0..3).map(|j| (k + j + 1).saturating_sub(3)).collect();
        let refs: Vec<&[f32]> = idx.iter().map(|&j| scans[j].as_slice()).collect();
        let hs: Vec<f64> = idx.iter().map(|&j| headings[j]).collect();
        assert_eq!(got, cut(&p, &s, &refs, &hs), "after {} scans ({idx:?})", k + 1);
    }
    assert_eq!(stream.pushed(), 5);
    stream.reset();
    stream.push_and_cut(&scans[4], headings[4], &mut got).unwrap();
    assert_eq!(got, cut(&p, &s, &[&scans[4], &scans[4], &scans[4]], &[headings[4]; 3]));
}

#[test]
fn sequence_rows_repeat_the_first_scan_and_use_the_odometry() {
    let s = sensor(80, 0.5);
    let scans: Vec<Scan> = (0..4)
        .map(|k| Scan { seq: k as u64 * 2, time: k as f64 * 0.1, ranges: room(80, k as f32) })
        .collect();
    let mut seq = Sequence {
        name: "hand".into(),
        prefix: "hand".into(),
        sensor: s.clone(),
        scans: scans.clone(),
        labels: Default::default(),
        odom: None,
    };
    let p = CutoutParams::temporal(3, Odometry::Rotation);
    let r = |k: usize| scans[k].ranges.as_slice();
    // Without odometry: zero motion.
    assert_eq!(sequence_cutouts(&seq, 0, &p).unwrap(), cut(&p, &s, &[r(0), r(0), r(0)], &[0.0; 3]));
    seq.odom = Some(
        (0..4)
            .map(|k| crate::dataset::Odom { seq: k * 2, time: k as f64 * 0.1, pose: crate::pose::pose(0.0, 0.0, k as f64 * 0.02) })
            .collect(),
    );
    let got = sequence_cutouts(&seq, 3, &p).unwrap();
    let expect = cut(&p, &s, &[r(1), r(2), r(3)], &[0.02, 0.04, 0.06]);
    for (a, b) in got.iter().zip(&expect) {
        assert!((a - b).abs() < 1e-6);
    }
    let e = sequence_cutouts(&seq, 4, &p).unwrap_err().to_string();
    assert!(e.contains("row 4") && e.contains("4 scans"), "{e}");
}

/// A robot turning on the spot through pi: its yaw, as ROS (atan2) and the simulator write it,
/// jumps from +pi to -pi inside the T=5 window. The past windows must shift by the small turn
/// between the scans, exactly as for the same odometry written without the jump (before the
/// fix they read padding: cutouts 2 m apart).
#[test]
fn odometry_turning_through_pi_shifts_like_the_unwrapped_odometry() {
    let s = sensor(90, 1.0);
    let scans: Vec<Vec<f32>> = (0..5).map(|k| (0..90).map(|i| 2.0 + ((i * 7 + k * 3) % 11) as f32 * 0.3).collect()).collect();
    let refs: Vec<&[f32]> = scans.iter().map(Vec::as_slice).collect();
    // 3.0, 3.05, ... 3.2 rad: crosses pi between the third and the fourth scan.
    let unwrapped: Vec<f64> = (0..5).map(|k| 3.0 + 0.05 * k as f64).collect();
    let wrapped: Vec<f64> = unwrapped.iter().map(|a| a.sin().atan2(a.cos())).collect();
    assert!(wrapped[2] > 3.0 && wrapped[3] < -3.0, "the test odometry must jump at the seam: {wrapped:?}");
    let p = CutoutParams::temporal(5, Odometry::Rotation);
    let (jumping, smooth) = (cut(&p, &s, &refs, &wrapped), cut(&p, &s, &refs, &unwrapped));
    let worst = jumping.iter().zip(&smooth).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(worst < 1e-5, "cutouts differ by {worst} m between the wrapped and the unwrapped odometry");
    // The turn is applied, not ignored: without odometry the past windows differ.
    assert_ne!(cut(&CutoutParams::temporal(5, Odometry::None), &s, &refs, &[]), jumping);
    // The streaming builder (the cutout-builder service) agrees.
    let mut stream = TemporalCutouts::new(&p, &s).unwrap();
    let mut got = vec![0.0; jumping.len()];
    for (scan, h) in scans.iter().zip(&wrapped) {
        stream.push_and_cut(scan, *h, &mut got).unwrap();
    }
    assert_eq!(got, jumping);
}

#[test]
fn wrong_inputs_are_errors() {
    let s = sensor(50, 0.5);
    let scan = vec![2.0f32; 50];
    let p = CutoutParams::temporal(2, Odometry::Rotation);
    let mut b = CutoutBuilder::new(&p, &s).unwrap();
    let mut out = vec![0.0; b.output_len()];
    let e = b.build_into(&[&scan], &[0.0], &mut out).unwrap_err().to_string();
    assert!(e.contains("1 scans") && e.contains("time_steps = 2"), "{e}");
    let e = b.build_into(&[&scan, &scan[..49]], &[0.0, 0.0], &mut out).unwrap_err().to_string();
    assert!(e.contains("scan 1") && e.contains("49 beams") && e.contains("50"), "{e}");
    let e = b.build_into(&[&scan, &scan], &[], &mut out).unwrap_err().to_string();
    assert!(e.contains("heading"), "{e}");
    let e = b.build_into(&[&scan, &scan], &[0.0, f64::NAN], &mut out).unwrap_err().to_string();
    assert!(e.contains("scan 1") && e.contains("NaN"), "{e}");
    let e = b.build_into(&[&scan, &scan], &[0.0, 0.0], &mut out[1..]).unwrap_err().to_string();
    assert!(e.contains("4799") && e.contains("4800"), "{e}");
    assert_eq!(b.shape(), [50, 2, 48]);
    // A sequence of another geometry is refused, not cut with the wrong angles.
    let other = Sequence {
        name: "other".into(),
        prefix: "other".into(),
        sensor: sensor(50, 0.6),
        scans: vec![Scan { seq: 0, time: 0.0, ranges: scan.clone() }],
        labels: Default::default(),
        odom: None,
    };
    let e = b.sequence_row_into(&other, 0, &mut out).unwrap_err().to_string();
    assert!(e.contains("other") && e.contains("degrees"), "{e}");
}
