//! Golden: vote targets (see ../shared/golden/README.md, "Vote targets").

use crate::common::{golden_dir, leigh_dir};
use drow_core::dataset::Sequence;
use drow_core::targets::vote_targets;

#[test]
fn vote_targets_of_every_labelled_frame() {
    let test = "golden vote targets";
    let (Some(golden), Some(data)) = (golden_dir(test), leigh_dir(test)) else { return };
    let seq = Sequence::load(data.join("leigh_pos1"), None).unwrap();
    let frames = drow_io::npy::read(golden.join("leigh_pos1_target_frames.npy")).unwrap();
    let classes = drow_io::npy::read(golden.join("leigh_pos1_target_class.npy")).unwrap();
    let offsets = drow_io::npy::read(golden.join("leigh_pos1_target_offset.npy")).unwrap();
    let rows: Vec<usize> = frames.data.iter().map(|&r| r as usize).collect();
    assert_eq!(rows, seq.labelled_rows(), "golden frames are the labelled rows");
    let n = seq.sensor.n_beams;
    assert_eq!(classes.shape, vec![rows.len(), n]);
    assert_eq!(offsets.shape, vec![rows.len(), n, 2]);
    let mut foreground = 0;
    for (f, &row) in rows.iter().enumerate() {
        let t = vote_targets(&seq.sensor, &seq.scans[row].ranges, seq.labels_at(row).unwrap()).unwrap();
        for i in 0..n {
            assert_eq!(t.classes[i].index() as f64, classes.data[f * n + i], "row {row} beam {i}: class");
            for c in 0..2 {
                let want = offsets.data[(f * n + i) * 2 + c];
                let got = t.offsets[i][c] as f64;
                assert!((got - want).abs() <= 1e-6, "row {row} beam {i}: offset[{c}] {got} vs golden {want}");
            }
        }
        foreground += t.foreground_count();
    }
    assert!(foreground > 1000, "the frames hold {foreground} foreground beams");
}
