//! `drow cutouts`: the .npy it writes for frame 57 of leigh_pos1 equals the reference's.

use crate::common::{drow, drow_ok, golden_dir, leigh_dir};
use std::path::Path;

/// Index of csv row 57 among the golden frames `[0, 3, 10, 57, 123, 399]`.
const FRAME_57: usize = 3;

/// Runs `drow cutouts --frame 57 ARGS --out F` and compares F with frame 57 of `golden`.
fn compare(data: &Path, extra: &[&str], golden: &Path) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("cutouts.npy");
    let mut args = vec!["cutouts", "--data", data.to_str().unwrap(), "--frame", "57"];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--out", out.to_str().unwrap()]);
    let stdout = drow_ok(&args);
    assert!(stdout.contains("row 57"), "{stdout}");
    let ours = drow_io::npy::read(&out).unwrap();
    let want = drow_io::npy::read(golden).unwrap();
    let [_, n, t, s] = want.shape[..] else { panic!("golden shape {:?}", want.shape) };
    assert_eq!(ours.shape, vec![n, t, s], "{extra:?}");
    assert_eq!(ours.descr, "<f4");
    let frame = &want.data[FRAME_57 * n * t * s..(FRAME_57 + 1) * n * t * s];
    let worst = ours.data.iter().zip(frame).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(worst <= 1e-4, "{extra:?}: max |diff| {worst}");
}

#[test]
fn cutouts_t1_and_t5_fixed_match_the_reference() {
    let test = "drow cutouts T1/T5_fixed";
    let (Some(golden), Some(data)) = (golden_dir(test), leigh_dir(test)) else { return };
    let seq = data.join("leigh_pos1");
    compare(&seq, &["--time-steps", "1", "--odometry", "none"], &golden.join("leigh_pos1_cutouts_T1.npy"));
    compare(&seq, &["--time-steps", "5", "--odometry", "none"], &golden.join("leigh_pos1_cutouts_T5_fixed.npy"));
}

#[test]
fn cutouts_t5_rotation_reads_the_sequence_odometry() {
    let test = "drow cutouts T5_odom";
    let (Some(golden), Some(data)) = (golden_dir(test), leigh_dir(test)) else { return };
    // The recording has no odometry; give it the reference's synthetic one as PREFIX.odom2.
    let dir = tempfile::tempdir().unwrap();
    for ext in ["csv", "sensor.json", "wp", "wc", "wa"] {
        std::fs::copy(data.join(format!("leigh_pos1.{ext}")), dir.path().join(format!("leigh_pos1.{ext}"))).unwrap();
    }
    std::fs::copy(golden.join("leigh_pos1.odom2"), dir.path().join("leigh_pos1.odom2")).unwrap();
    let want = golden.join("leigh_pos1_cutouts_T5_odom.npy");
    compare(&dir.path().join("leigh_pos1"), &["--time-steps", "5", "--odometry", "rotation"], &want);
    // The same through --odom, on the original recording.
    let odom = golden.join("leigh_pos1.odom2");
    let extra = ["--time-steps", "5", "--odometry", "rotation", "--odom", odom.to_str().unwrap()];
    compare(&data.join("leigh_pos1"), &extra, &want);
}

#[test]
fn bad_requests_fail_with_one_clear_line() {
    let Some(data) = leigh_dir("drow cutouts errors") else { return };
    let seq = data.join("leigh_pos1");
    let seq = seq.to_str().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.npy");
    let out = out.to_str().unwrap();
    for (args, needle) in [
        (vec!["--frame", "400"], "row 400 is out of range"),
        (vec!["--frame", "3", "--time-steps", "5", "--odometry", "rotation"], "leigh_pos1.odom2 does not exist"),
        (vec!["--frame", "3", "--time-steps", "0"], "time_steps = 0"),
        (vec!["--frame", "3", "--odom", "/nonexistent/o.odom2"], "/nonexistent/o.odom2"),
    ] {
        let mut full = vec!["cutouts", "--data", seq, "--out", out];
        full.extend(args.iter().copied());
        let res = drow(&full);
        let stderr = String::from_utf8_lossy(&res.stderr);
        assert!(!res.status.success(), "{args:?} succeeded");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
    assert!(!Path::new(out).exists(), "no output on error");
    let res = drow(&["cutouts", "--data", "/nonexistent/seq", "--frame", "0", "--out", out]);
    assert!(String::from_utf8_lossy(&res.stderr).contains("/nonexistent/seq.csv"));
}
