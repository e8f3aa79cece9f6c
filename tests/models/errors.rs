//! Models that do not fit are clear errors naming the file: cutouts other than the model's,
//! a metadata that disagrees with the network, a file that is not ONNX, no `drow` metadata.

use drow_core::cutout::{CutoutParams, Odometry};
use drow_core::model::METADATA_KEY;
use drow_io::onnx_props::{read_metadata, rewrite_metadata};
use std::path::Path;
use super::common::{drow_err, load, smoke};

fn drow_meta(path: &Path) -> serde_json::Value {
    let (_, text) = read_metadata(path).unwrap().into_iter().find(|(k, _)| k == METADATA_KEY).expect("drow metadata");
    serde_json::from_str(&text).unwrap()
}

#[test]
fn configured_cutouts_must_equal_the_models() {
    let model = load(&smoke().fp32).unwrap();
    let own = model.meta().cutout.clone();
    model.meta().check_cutouts(&own, model.path()).unwrap();
    for other in [CutoutParams { time_steps: 5, ..own.clone() }, CutoutParams { odometry: Odometry::Rotation, ..own.clone() }, CutoutParams { samples: 32, ..own }] {
        let e = model.meta().check_cutouts(&other, model.path()).unwrap_err().to_string();
        assert!(e.contains("drow3-t1.onnx") && e.contains("trained on cutouts"), "{e}");
    }
}

#[test]
fn metadata_disagreeing_with_the_network_is_refused() {
    let s = smoke();
    let bad = s.dir.join("claims-t5.onnx");
    let mut meta = drow_meta(&s.fp32);
    meta["cutout"]["time_steps"] = 5.into();
    meta["fusion"] = "late".into();
    rewrite_metadata(&s.fp32, &bad, METADATA_KEY, Some(&meta.to_string())).unwrap();
    let e = load(&bad).err().expect("refused").to_string();
    assert!(e.contains("claims-t5.onnx") && e.contains("disagrees with its metadata"), "{e}");
    let e = drow_err(&["detect", "--model", bad.to_str().unwrap(), "--data", s.data.join("test").to_str().unwrap(), "--out", "-"]);
    assert!(e.contains("claims-t5.onnx") && e.contains("disagrees"), "{e}");

    let garbled = s.dir.join("garbled.onnx");
    rewrite_metadata(&s.fp32, &garbled, METADATA_KEY, Some("{\"format\": ")).unwrap();
    let e = load(&garbled).err().expect("refused").to_string();
    assert!(e.contains("garbled.onnx") && e.contains("not a valid DROW model description"), "{e}");
}

#[test]
fn non_onnx_and_foreign_models_are_named() {
    let s = smoke();
    let junk = s.dir.join("junk.onnx");
    std::fs::write(&junk, b"this is not a protobuf").unwrap();
    let e = load(&junk).err().expect("refused").to_string();
    assert!(e.contains("junk.onnx") && e.contains("not an ONNX model"), "{e}");

    let foreign = s.dir.join("foreign.onnx");
    rewrite_metadata(&s.fp32, &foreign, METADATA_KEY, None).unwrap();
    let e = load(&foreign).err().expect("refused").to_string();
    assert!(e.contains("foreign.onnx") && e.contains("no 'drow' metadata"), "{e}");
    let val = s.data.join("val");
    for args in [
        vec!["detect", "--model", foreign.to_str().unwrap(), "--data", val.to_str().unwrap(), "--out", "-"],
        vec!["tune-voting", "--model", junk.to_str().unwrap(), "--data", val.to_str().unwrap()],
        vec!["tune-voting", "--model", s.fp32.to_str().unwrap(), "--data", val.to_str().unwrap(), "--also", foreign.to_str().unwrap(), "--in-place"],
    ] {
        let e = drow_err(&args);
        assert!(e.contains("junk.onnx") || e.contains("foreign.onnx"), "{e}");
    }
    let e = drow_err(&["detect", "--model", s.dir.join("absent.onnx").to_str().unwrap(), "--data", val.to_str().unwrap(), "--out", "-"]);
    assert!(e.contains("absent.onnx") && e.contains("does not exist"), "{e}");
}
