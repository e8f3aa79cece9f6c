//! Golden: cutouts (see ../shared/golden/README.md, "Cutouts").

use crate::common::{golden_dir, leigh_dir};
use drow_core::cutout::{CutoutBuilder, CutoutParams, Odometry};
use drow_core::dataset::{read_odom, Sequence};
use std::path::Path;

/// Csv rows of the golden frames.
const FRAMES: [usize; 6] = [0, 3, 10, 57, 123, 399];

/// Compares our cutouts of every golden frame with `leigh_pos1_cutouts_{name}.npy`.
fn check(name: &str, params: CutoutParams, odometry_file: Option<&str>) {
    let test = format!("golden cutouts {name}");
    let (Some(golden), Some(data)) = (golden_dir(&test), leigh_dir(&test)) else { return };
    let mut seq = Sequence::load(data.join("leigh_pos1"), None).unwrap();
    if let Some(file) = odometry_file {
        seq.odom = Some(read_odom(&golden.join(file)).unwrap());
    }
    let expected = drow_io::npy::read(golden.join(format!("leigh_pos1_cutouts_{name}.npy"))).unwrap();
    let mut builder = CutoutBuilder::new(&params, &seq.sensor).unwrap();
    let [n, t, s] = builder.shape();
    assert_eq!(expected.shape, vec![FRAMES.len(), n, t, s]);
    let mut out = vec![0.0f32; builder.output_len()];
    for (f, &row) in FRAMES.iter().enumerate() {
        builder.sequence_row_into(&seq, row, &mut out).unwrap();
        let want = &expected.data[f * out.len()..(f + 1) * out.len()];
        let (worst, at) = out
            .iter()
            .zip(want)
            .enumerate()
            .map(|(k, (a, b))| ((*a as f64 - b).abs(), k))
            .fold((0.0, 0), |m, x| if x.0 > m.0 { x } else { m });
        let (beam, step, sample) = (at / (t * s), at / s % t, at % s);
        assert!(
            worst <= 1e-4,
            "{name} row {row}: beam {beam} t {step} sample {sample}: {} vs golden {} (|diff| {worst})",
            out[at],
            want[at]
        );
    }
}

#[test]
fn cutouts_t1() {
    check("T1", CutoutParams::default(), None);
}

#[test]
fn cutouts_t5_fixed() {
    check("T5_fixed", CutoutParams::temporal(5, Odometry::None), None);
}

#[test]
fn cutouts_t5_odometry_rotation() {
    check("T5_odom", CutoutParams::temporal(5, Odometry::Rotation), Some("leigh_pos1.odom2"));
}

/// The rotation golden file really exercises the odometry: without it the result differs.
#[test]
fn t5_odometry_differs_from_fixed() {
    let Some(golden) = golden_dir("golden cutouts T5_odom vs T5_fixed") else { return };
    let a = drow_io::npy::read(golden.join("leigh_pos1_cutouts_T5_odom.npy")).unwrap();
    let b = drow_io::npy::read(Path::new(&golden).join("leigh_pos1_cutouts_T5_fixed.npy")).unwrap();
    let differing = a.data.iter().zip(&b.data).filter(|(x, y)| (*x - *y).abs() > 1e-3).count();
    assert!(differing > 1000, "only {differing} values differ");
}
