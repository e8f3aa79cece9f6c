//! Minimal `.npy` (NumPy format 1.0/2.0) reading and writing: C-order, little-endian.
//!
//! The trainer reads the shards this writes, and the golden tests read the reference
//! arrays, so this is the one bridge between Rust tensors and Python.

use drow_core::error::{Error, Result};
use std::path::Path;

/// Element types this module reads and writes.
pub trait Element: Copy {
    const DESCR: &'static str;
    fn write_le(self, out: &mut Vec<u8>);
}

macro_rules! element {
    ($t:ty, $d:expr) => {
        impl Element for $t {
            const DESCR: &'static str = $d;
            fn write_le(self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
        }
    };
}
element!(f32, "<f4");
element!(f64, "<f8");
element!(i64, "<i8");
element!(i32, "<i4");
element!(u8, "|u1");

/// Serialises an array to `.npy` bytes.
pub fn to_bytes<T: Element>(shape: &[usize], data: &[T]) -> Vec<u8> {
    assert_eq!(shape.iter().product::<usize>(), data.len(), "npy shape does not match data length");
    let shape_txt = match shape {
        [n] => format!("({n},)"),
        _ => format!("({})", shape.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")),
    };
    let mut header = format!("{{'descr': '{}', 'fortran_order': False, 'shape': {}, }}", T::DESCR, shape_txt);
    // Magic (6) + version (2) + length (2) + header + '\n' must align to 64 bytes.
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len() * 8);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for &x in data {
        x.write_le(&mut out);
    }
    out
}

/// Writes an array to a `.npy` file.
pub fn write<T: Element>(path: impl AsRef<Path>, shape: &[usize], data: &[T]) -> Result<()> {
    let path = path.as_ref();
    std::fs::write(path, to_bytes(shape, data)).map_err(|e| Error::io(path, e))
}

/// An array read from `.npy`, converted to f64 (exact for every supported type).
#[derive(Clone, Debug)]
pub struct Array {
    pub shape: Vec<usize>,
    pub descr: String,
    pub data: Vec<f64>,
}

impl Array {
    pub fn to_f32(&self) -> Vec<f32> {
        self.data.iter().map(|&x| x as f32).collect()
    }
    pub fn len(&self) -> usize {
        self.data.len()
    }
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
}

/// Reads a `.npy` file of f4, f8, i8, i4, i2, u1, i1 or b1 elements.
pub fn read(path: impl AsRef<Path>) -> Result<Array> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    from_bytes(&bytes).map_err(|m| Error::format(path, format!("not a readable .npy: {m}")))
}

pub fn from_bytes(bytes: &[u8]) -> std::result::Result<Array, String> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err("missing NUMPY magic".into());
    }
    let (hlen, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
        v => return Err(format!("unsupported version {v}")),
    };
    let header = std::str::from_utf8(bytes.get(start..start + hlen).ok_or("truncated header")?).map_err(|e| e.to_string())?;
    let descr = dict_value(header, "descr").ok_or("no descr")?.trim_matches(|c| c == '\'' || c == '"').to_string();
    if dict_value(header, "fortran_order").is_some_and(|v| v.trim() == "True") {
        return Err("fortran_order arrays are not supported".into());
    }
    let shape_txt = dict_value(header, "shape").ok_or("no shape")?;
    let shape: Vec<usize> = shape_txt
        .trim_matches(|c| c == '(' || c == ')')
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().map_err(|_| format!("bad shape {shape_txt}")))
        .collect::<std::result::Result<_, _>>()?;
    let n: usize = shape.iter().product();
    let body = &bytes[start + hlen..];
    let width = match descr.as_str() {
        "<f4" | "<i4" => 4,
        "<f8" | "<i8" => 8,
        "<i2" => 2,
        "|u1" | "|i1" | "|b1" => 1,
        d => return Err(format!("unsupported dtype {d}")),
    };
    if body.len() < n * width {
        return Err(format!("truncated data: {} bytes for {n} elements of {width}", body.len()));
    }
    let mut data = Vec::with_capacity(n);
    for c in body[..n * width].chunks_exact(width) {
        data.push(match descr.as_str() {
            "<f4" => f32::from_le_bytes(c.try_into().unwrap()) as f64,
            "<f8" => f64::from_le_bytes(c.try_into().unwrap()),
            "<i4" => i32::from_le_bytes(c.try_into().unwrap()) as f64,
            "<i8" => i64::from_le_bytes(c.try_into().unwrap()) as f64,
            "<i2" => i16::from_le_bytes(c.try_into().unwrap()) as f64,
            "|i1" => c[0] as i8 as f64,
            _ => c[0] as f64,
        });
    }
    Ok(Array { shape, descr, data })
}

/// The text after `'key':` in a NumPy header dict, up to the next top-level comma.
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let at = header.find(&format!("'{key}'"))? + key.len() + 2;
    let rest = header[at..].trim_start().strip_prefix(':')?;
    let mut depth = 0;
    for (i, ch) in rest.char_indices() {
        match ch {
            '(' => depth += 1,
            ')' => depth -= 1,
            ',' | '}' if depth == 0 => return Some(rest[..i].trim()),
            _ => {}
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip() {
        let data: Vec<f32> = (0..24).map(|i| i as f32 * 0.5).collect();
        let bytes = to_bytes(&[2, 3, 4], &data);
        assert_eq!(bytes.len() % 64, (24 * 4) % 64, "header is 64-byte aligned");
        let a = from_bytes(&bytes).unwrap();
        assert_eq!(a.shape, vec![2, 3, 4]);
        assert_eq!(a.to_f32(), data);
        let a = from_bytes(&to_bytes(&[3], &[1i64, -2, 3])).unwrap();
        assert_eq!((a.shape, a.data), (vec![3], vec![1.0, -2.0, 3.0]));
    }

    #[test]
    fn truncated_is_an_error() {
        let bytes = to_bytes(&[10], &[0f32; 10]);
        let e = from_bytes(&bytes[..bytes.len() - 3]).unwrap_err();
        assert!(e.contains("truncated"), "{e}");
        assert!(from_bytes(b"hello world").is_err());
    }
}
