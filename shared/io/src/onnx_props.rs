//! ONNX `metadata_props` read and rewrite, on the protobuf bytes directly: the tuned voting
//! parameters (paper: "Voting", tuned on validation data) are written into an exported model
//! without the Python `onnx` package and without a protobuf crate.
//!
//! Only the top level of `ModelProto` is parsed: field 14 (`metadata_props`, repeated
//! `StringStringEntryProto { key = 1, value = 2 }`) is decoded, every other field — the graph,
//! opsets, producer — is copied byte for byte, in its original order.

use drow_core::error::{Error, Result};
use drow_core::model::{ModelMeta, METADATA_KEY};
use std::path::Path;

/// `ModelProto.metadata_props`.
const FIELD_METADATA_PROPS: u64 = 14;
/// `StringStringEntryProto.key` / `.value`.
const FIELD_KEY: u64 = 1;
const FIELD_VALUE: u64 = 2;

const WIRE_VARINT: u64 = 0;
const WIRE_FIXED64: u64 = 1;
const WIRE_LEN: u64 = 2;
const WIRE_FIXED32: u64 = 5;

/// One top-level field of a message: its number and the bytes it spans (tag included).
#[derive(Clone, Copy, Debug)]
struct Field {
    number: u64,
    wire: u64,
    /// `start..end` of the whole field (tag, length, payload).
    start: usize,
    end: usize,
    /// `payload..end` is a length-delimited field's content.
    payload: usize,
}

fn read_varint(bytes: &[u8], pos: &mut usize) -> std::result::Result<u64, String> {
    let mut value = 0u64;
    for shift in (0..64).step_by(7) {
        let b = *bytes.get(*pos).ok_or("truncated varint")?;
        *pos += 1;
        value |= u64::from(b & 0x7f) << shift;
        if b & 0x80 == 0 {
            return Ok(value);
        }
    }
    Err("varint longer than 10 bytes".into())
}

fn write_varint(mut v: u64, out: &mut Vec<u8>) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// Splits a message into its fields; the error says where the bytes stop making sense.
fn fields(bytes: &[u8]) -> std::result::Result<Vec<Field>, String> {
    let mut out = Vec::new();
    let mut pos = 0;
    while pos < bytes.len() {
        let start = pos;
        let tag = read_varint(bytes, &mut pos).map_err(|e| format!("byte {start}: {e}"))?;
        let (number, wire) = (tag >> 3, tag & 7);
        if number == 0 {
            return Err(format!("byte {start}: field number 0"));
        }
        let payload = pos;
        let len = match wire {
            WIRE_VARINT => {
                read_varint(bytes, &mut pos).map_err(|e| format!("byte {payload}: {e}"))?;
                0
            }
            WIRE_FIXED64 => 8,
            WIRE_FIXED32 => 4,
            WIRE_LEN => {
                let len = read_varint(bytes, &mut pos).map_err(|e| format!("byte {payload}: {e}"))?;
                usize::try_from(len).map_err(|_| format!("byte {payload}: length {len} too large"))?
            }
            other => return Err(format!("byte {start}: unsupported wire type {other} (field {number})")),
        };
        let content = pos;
        pos = pos.checked_add(len).filter(|&e| e <= bytes.len()).ok_or_else(|| {
            format!("byte {start}: field {number} of {len} bytes runs past the end ({} bytes)", bytes.len())
        })?;
        out.push(Field { number, wire, start, end: pos, payload: if wire == WIRE_LEN { content } else { payload } });
    }
    Ok(out)
}

/// Decodes one `StringStringEntryProto`.
fn decode_entry(bytes: &[u8]) -> std::result::Result<(String, String), String> {
    let (mut key, mut value) = (String::new(), String::new());
    for f in fields(bytes)? {
        if f.wire != WIRE_LEN || !(f.number == FIELD_KEY || f.number == FIELD_VALUE) {
            continue;
        }
        let text = std::str::from_utf8(&bytes[f.payload..f.end]).map_err(|_| "metadata entry is not UTF-8".to_string())?;
        if f.number == FIELD_KEY {
            key = text.to_string();
        } else {
            value = text.to_string();
        }
    }
    Ok((key, value))
}

fn encode_entry(key: &str, value: &str, out: &mut Vec<u8>) {
    let mut entry = Vec::with_capacity(key.len() + value.len() + 8);
    for (number, text) in [(FIELD_KEY, key), (FIELD_VALUE, value)] {
        write_varint((number << 3) | WIRE_LEN, &mut entry);
        write_varint(text.len() as u64, &mut entry);
        entry.extend_from_slice(text.as_bytes());
    }
    write_varint((FIELD_METADATA_PROPS << 3) | WIRE_LEN, out);
    write_varint(entry.len() as u64, out);
    out.extend_from_slice(&entry);
}

/// Whether the top level looks like a `ModelProto`: a graph (field 7) is present.
fn has_graph(fields: &[Field]) -> bool {
    fields.iter().any(|f| f.number == 7 && f.wire == WIRE_LEN)
}

fn parse_model(bytes: &[u8], path: &Path) -> Result<Vec<Field>> {
    let fs = fields(bytes).map_err(|e| Error::format(path, format!("not an ONNX model (protobuf: {e})")))?;
    if !has_graph(&fs) {
        return Err(Error::format(path, "not an ONNX model (no graph)"));
    }
    Ok(fs)
}

/// The `metadata_props` of an ONNX model's bytes, in file order; `path` names it in errors.
pub fn metadata_from_bytes(bytes: &[u8], path: &Path) -> Result<Vec<(String, String)>> {
    parse_model(bytes, path)?
        .iter()
        .filter(|f| f.number == FIELD_METADATA_PROPS && f.wire == WIRE_LEN)
        .map(|f| decode_entry(&bytes[f.payload..f.end]).map_err(|e| Error::format(path, format!("metadata_props: {e}"))))
        .collect()
}

/// The `metadata_props` of the ONNX model file `path`.
pub fn read_metadata(path: &Path) -> Result<Vec<(String, String)>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    metadata_from_bytes(&bytes, path)
}

/// The raw `drow` metadata JSON of the model file `path` (an error naming it where it has none).
pub fn read_drow_metadata(path: &Path) -> Result<String> {
    read_metadata(path)?
        .into_iter()
        .find(|(k, _)| k == METADATA_KEY)
        .map(|(_, v)| v)
        .ok_or_else(|| Error::format(path, format!("not a DROW model: no '{METADATA_KEY}' metadata")))
}

/// Rewrites the `drow` metadata of `input` into `output` (which may be `input`) with `edit`
/// applied to its JSON object; every other field and byte is kept. The result must still parse
/// as a model description.
pub fn edit_drow_metadata(input: &Path, output: &Path, edit: impl FnOnce(&mut serde_json::Map<String, serde_json::Value>)) -> Result<()> {
    let text = read_drow_metadata(input)?;
    let mut value: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| Error::format(input, format!("'{METADATA_KEY}' metadata is not JSON: {e}")))?;
    let obj = value.as_object_mut().ok_or_else(|| Error::format(input, format!("'{METADATA_KEY}' metadata is not a JSON object")))?;
    edit(obj);
    let text = value.to_string();
    ModelMeta::from_json(&text, input)?;
    rewrite_metadata(input, output, METADATA_KEY, Some(&text))
}

/// The DROW description of the model at `path`, read from its metadata without ONNX Runtime:
/// what the cutout builder and the voting publisher need (the inference worker checks the rest).
pub fn read_model_meta(path: &Path) -> Result<ModelMeta> {
    let props = read_metadata(path)?;
    let value = props.iter().find(|(k, _)| k == METADATA_KEY).map(|(_, v)| v.as_str());
    ModelMeta::from_metadata(value, path)
}

/// The model bytes with metadata entry `key` set to `value` (`None`: removed). An existing
/// entry is replaced where it stands (duplicates of it are dropped); a new one is appended.
/// Every other byte is kept.
pub fn with_metadata(bytes: &[u8], path: &Path, key: &str, value: Option<&str>) -> Result<Vec<u8>> {
    let fs = parse_model(bytes, path)?;
    let mut out = Vec::with_capacity(bytes.len() + value.map_or(0, str::len) + 16);
    let mut written = false;
    for f in &fs {
        if f.number == FIELD_METADATA_PROPS && f.wire == WIRE_LEN {
            let (k, _) = decode_entry(&bytes[f.payload..f.end]).map_err(|e| Error::format(path, format!("metadata_props: {e}")))?;
            if k == key {
                if let (Some(v), false) = (value, written) {
                    encode_entry(key, v, &mut out);
                    written = true;
                }
                continue;
            }
        }
        out.extend_from_slice(&bytes[f.start..f.end]);
    }
    if let (Some(v), false) = (value, written) {
        encode_entry(key, v, &mut out);
    }
    Ok(out)
}

/// Writes `input` with metadata `key` set to `value` (`None`: removed) to `output`, which may
/// be `input` itself: the new file is written beside it and renamed over it, so a reader
/// never sees half a model.
pub fn rewrite_metadata(input: &Path, output: &Path, key: &str, value: Option<&str>) -> Result<()> {
    let bytes = std::fs::read(input).map_err(|e| Error::io(input, e))?;
    let new = with_metadata(&bytes, input, key, value)?;
    let name = output.file_name().ok_or_else(|| Error::Invalid(format!("output path {} has no file name", output.display())))?;
    let tmp = output.with_file_name(format!(".{}.tmp-{}", name.to_string_lossy(), std::process::id()));
    std::fs::write(&tmp, &new).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, output).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(output, e)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A ModelProto-shaped message: ir_version, producer, an opaque graph, two entries.
    fn model() -> Vec<u8> {
        let mut m = vec![0x08, 0x08]; // ir_version = 8
        m.extend([0x12, 0x03, b'a', b'b', b'c']); // producer_name = "abc"
        encode_entry("first", "1", &mut m);
        m.extend([0x3a, 0x04, 1, 2, 3, 4]); // graph (field 7), opaque here
        encode_entry("drow", "{\"old\":true}", &mut m);
        m.extend([0x42, 0x02, 0x10, 0x11]); // opset_import (field 8)
        m
    }

    #[test]
    fn replaces_in_place_and_keeps_everything_else() {
        let p = Path::new("m.onnx");
        let before = model();
        assert_eq!(
            metadata_from_bytes(&before, p).unwrap(),
            vec![("first".into(), "1".into()), ("drow".into(), "{\"old\":true}".into())]
        );
        let long = "x".repeat(300); // a two-byte length varint
        let after = with_metadata(&before, p, "drow", Some(&long)).unwrap();
        assert_eq!(metadata_from_bytes(&after, p).unwrap(), vec![("first".into(), "1".into()), ("drow".into(), long.clone())]);
        let tail = [0x42, 0x02, 0x10, 0x11];
        assert!(after.ends_with(&tail), "fields after the entry keep their order");
        // Setting the old value back gives the original bytes.
        assert_eq!(with_metadata(&after, p, "drow", Some("{\"old\":true}")).unwrap(), before);
        let removed = with_metadata(&before, p, "drow", None).unwrap();
        assert_eq!(metadata_from_bytes(&removed, p).unwrap(), vec![("first".into(), "1".into())]);
        let added = with_metadata(&removed, p, "new", Some("v")).unwrap();
        assert_eq!(metadata_from_bytes(&added, p).unwrap().last().unwrap(), &("new".to_string(), "v".to_string()));
    }

    #[test]
    fn non_models_are_refused_with_the_path() {
        let p = Path::new("junk.onnx");
        let e = metadata_from_bytes(b"hello, this is text", p).unwrap_err().to_string();
        assert!(e.contains("junk.onnx") && e.contains("not an ONNX model"), "{e}");
        let mut truncated = model();
        truncated.truncate(truncated.len() - 1);
        let e = with_metadata(&truncated, p, "drow", Some("x")).unwrap_err().to_string();
        assert!(e.contains("runs past the end"), "{e}");
        let e = metadata_from_bytes(&[0x08, 0x01], p).unwrap_err().to_string();
        assert!(e.contains("no graph"), "{e}");
    }

    #[test]
    fn rewrite_in_place_via_rename() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.onnx");
        std::fs::write(&path, model()).unwrap();
        rewrite_metadata(&path, &path, "drow", Some("{}")).unwrap();
        assert_eq!(read_metadata(&path).unwrap()[1].1, "{}");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no temporary file left");
        let e = read_metadata(&dir.path().join("absent.onnx")).unwrap_err().to_string();
        assert!(e.contains("absent.onnx"), "{e}");
    }
}
