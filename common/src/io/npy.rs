//! NumPy `.npy` arrays: `(N, >= 3)` clouds and `(4, 4)` transforms.
//!
//! A compact parser of our own (format versions 1-3): the header dict is tiny
//! and a crate would not report byte offsets. Accepted dtypes: every float
//! (`f2`, `f4`, `f8`) and integer (`i1`..`i8`, `u1`..`u8`) in either byte order
//! (`<`, `>`, `|`, `=`); C order only. A cloud is the first three columns.

use super::bytes::{need, read_file, read_points, write_file, Scalar, HEADER_LIMIT, MAX_POINTS};
use super::error::{Pos, Result, ScanError};
use crate::PointCloud;
use std::path::Path;

const MAGIC: &[u8] = b"\x93NUMPY";

/// A decoded array: its shape and its values in C order, as `f64`.
#[derive(Clone, Debug, PartialEq)]
pub struct NpyArray {
    pub shape: Vec<usize>,
    pub data: Vec<f64>,
}

/// Reads a `(N, >= 3)` array of any float or integer dtype as a cloud (columns x y z first).
pub fn read_npy_cloud(path: &Path) -> Result<PointCloud> {
    read_points(path, npy_points)
}

/// The first three columns of a `(N, >= 3)` array, before the finite-value checks.
pub fn npy_points(path: &Path, data: &[u8]) -> Result<Vec<[f64; 3]>> {
    let arr = parse_npy(path, data)?;
    if arr.shape.len() != 2 || arr.shape[1] < 3 {
        return Err(ScanError::Unsupported {
            path: path.to_path_buf(),
            at: Pos::Byte(10),
            what: format!(
                "array shape {:?}, expected (N, >= 3) with x y z first",
                arr.shape
            ),
        });
    }
    let cols = arr.shape[1];
    Ok(arr
        .data
        .chunks_exact(cols)
        .map(|c| [c[0], c[1], c[2]])
        .collect())
}

/// Reads any float or integer C-order array (values as `f64`).
pub fn read_npy(path: &Path) -> Result<NpyArray> {
    let data = read_file(path)?;
    parse_npy(path, &data)
}

/// Parses the bytes of an `.npy` file (see [`read_npy`]).
pub fn parse_npy(path: &Path, data: &[u8]) -> Result<NpyArray> {
    let bad = |at: u64, msg: String| ScanError::BadHeader {
        path: path.to_path_buf(),
        at: Pos::Byte(at),
        msg,
    };
    need(path, data, 0, 10)?;
    if &data[..6] != MAGIC {
        return Err(bad(0, "not an .npy file (bad magic)".into()));
    }
    let (len_bytes, start) = match data[6] {
        1 => (2usize, 10usize),
        2 | 3 => (4, 12),
        v => return Err(bad(6, format!("unknown .npy format version {v}"))),
    };
    need(path, data, 8, len_bytes as u64)?;
    let mut len = [0u8; 4];
    len[..len_bytes].copy_from_slice(&data[8..8 + len_bytes]);
    let header_len = u32::from_le_bytes(len) as usize;
    if header_len > HEADER_LIMIT {
        return Err(ScanError::HeaderTooLarge {
            path: path.to_path_buf(),
            limit: HEADER_LIMIT,
        });
    }
    need(path, data, start, header_len as u64)?;
    let header = String::from_utf8_lossy(&data[start..start + header_len]);
    let at = start as u64;
    let descr = dict_value(&header, "descr").ok_or_else(|| bad(at, "no 'descr' key".into()))?;
    let descr = descr.trim_matches(|c| c == '\'' || c == '"');
    let (scalar, big_endian) = dtype(descr).ok_or_else(|| ScanError::Unsupported {
        path: path.to_path_buf(),
        at: Pos::Byte(at),
        what: format!("dtype {descr:?} (float and integer arrays are read)"),
    })?;
    let fortran = dict_value(&header, "fortran_order")
        .ok_or_else(|| bad(at, "no 'fortran_order' key".into()))?;
    match fortran {
        "False" => {}
        "True" => {
            return Err(ScanError::Unsupported {
                path: path.to_path_buf(),
                at: Pos::Byte(at),
                what: "fortran_order arrays (save with C order)".into(),
            })
        }
        other => return Err(bad(at, format!("fortran_order is {other:?}"))),
    }
    let shape_text =
        dict_value(&header, "shape").ok_or_else(|| bad(at, "no 'shape' key".into()))?;
    let shape =
        parse_shape(shape_text).ok_or_else(|| bad(at, format!("bad shape {shape_text}")))?;
    let mut count: u64 = 1;
    for &d in &shape {
        count = count.saturating_mul(d as u64);
    }
    // Bytes are checked below; this only keeps the size arithmetic far from overflow.
    if count > 64 * MAX_POINTS {
        return Err(ScanError::AbsurdCount {
            path: path.to_path_buf(),
            at: Pos::Byte(at),
            count,
        });
    }
    let body = start + header_len;
    let size = scalar.size();
    need(path, data, body, count * size as u64)?;
    let values = data[body..body + count as usize * size]
        .chunks_exact(size)
        .map(|c| scalar.get(c, 0, big_endian))
        .collect();
    Ok(NpyArray {
        shape,
        data: values,
    })
}

/// A numpy type string (`<f4`, `|u1`, `>i8`, ...) as a scalar and its byte order.
fn dtype(descr: &str) -> Option<(Scalar, bool)> {
    let (order, ty) = descr.split_at_checked(1)?;
    let big_endian = match order {
        "<" | "|" | "=" => false,
        ">" => true,
        _ => return None,
    };
    let scalar = match ty {
        "f2" => Scalar::F16,
        "f4" => Scalar::F32,
        "f8" => Scalar::F64,
        "i1" => Scalar::I8,
        "u1" => Scalar::U8,
        "i2" => Scalar::I16,
        "u2" => Scalar::U16,
        "i4" => Scalar::I32,
        "u4" => Scalar::U32,
        "i8" => Scalar::I64,
        "u8" => Scalar::U64,
        _ => return None,
    };
    Some((scalar, big_endian))
}

/// The raw text of `key`'s value in a Python dict literal.
fn dict_value<'h>(header: &'h str, key: &str) -> Option<&'h str> {
    let quoted = [format!("'{key}'"), format!("\"{key}\"")];
    let k = quoted
        .iter()
        .find_map(|q| header.find(q.as_str()).map(|i| i + q.len()))?;
    let rest = header[k..].trim_start().strip_prefix(':')?.trim_start();
    let end = match rest.chars().next()? {
        '(' => rest.find(')')? + 1,
        q @ ('\'' | '"') => rest[1..].find(q)? + 2,
        _ => rest.find([',', '}']).unwrap_or(rest.len()),
    };
    Some(rest[..end].trim())
}

/// Parses `(a, b, ...)` into dimensions.
fn parse_shape(text: &str) -> Option<Vec<usize>> {
    let inner = text.strip_prefix('(')?.strip_suffix(')')?;
    inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().ok())
        .collect()
}

/// Writes a cloud as a `(N, 3)` little-endian float32 `.npy` (format 1.0).
pub fn write_npy_cloud(path: &Path, cloud: &PointCloud) -> Result<()> {
    let shape = [cloud.len(), 3];
    let mut out = npy_header("<f4", &shape);
    for v in cloud.as_flat() {
        out.extend_from_slice(&v.to_le_bytes());
    }
    write_file(path, &out)
}

/// Writes a float64 C-order array of `shape` (format 1.0).
pub fn write_npy_f64(path: &Path, shape: &[usize], values: &[f64]) -> Result<()> {
    if shape.iter().product::<usize>() != values.len() {
        return Err(ScanError::BadInput {
            path: path.to_path_buf(),
            msg: format!("shape {shape:?} does not hold {} values", values.len()),
        });
    }
    let mut out = npy_header("<f8", shape);
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
    write_file(path, &out)
}

/// Magic, version 1.0 and the dict, padded with spaces to a multiple of 64 bytes.
fn npy_header(descr: &str, shape: &[usize]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_text = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    let mut dict =
        format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_text}, }}");
    while (10 + dict.len() + 1) % 64 != 0 {
        dict.push(' ');
    }
    dict.push('\n');
    let mut out = MAGIC.to_vec();
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out
}
