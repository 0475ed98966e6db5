//! Transform files: 4x4 (or 3x4) as text, one row a line, or as `.npy`.

use super::bytes::write_file;
use super::error::{Pos, Result, ScanError};
use super::npy::read_npy;
use super::text::{check_rigid, numbers, push_rows, text_lines, transform_from_rows};
use crate::Transform;
use std::path::Path;

/// Reads a rigid transform: `.npy` (4x4 or 3x4, float32/64) or text (4 lines
/// of 4 numbers, or 3 lines with the `[0 0 0 1]` row implied). The result is
/// checked by [`check_rigid`].
pub fn read_transform(path: impl AsRef<Path>) -> Result<Transform> {
    let path = path.as_ref();
    let is_npy = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("npy"));
    let (t, at) = if is_npy {
        let arr = read_npy(path)?;
        let at = Pos::Byte(0);
        let t = match arr.shape.as_slice() {
            [4, 4] | [3, 4] => transform_from_rows(&arr.data),
            _ => None,
        };
        let t = t.ok_or_else(|| ScanError::BadTransform {
            path: path.to_path_buf(),
            at,
            msg: format!("array shape {:?}, expected (4, 4) or (3, 4)", arr.shape),
        })?;
        (t, at)
    } else {
        let lines = text_lines(path)?;
        let mut values = Vec::with_capacity(16);
        for (line, text) in &lines {
            let row = numbers(path, *line, text)?;
            if row.len() != 4 {
                return Err(ScanError::BadTransform {
                    path: path.to_path_buf(),
                    at: Pos::Line(*line),
                    msg: format!("{} numbers on a row, expected 4", row.len()),
                });
            }
            values.extend(row);
        }
        let last = lines.last().map_or(1, |(l, _)| *l);
        let t = match lines.len() {
            3 | 4 => transform_from_rows(&values),
            _ => None,
        };
        let t = t.ok_or_else(|| ScanError::BadTransform {
            path: path.to_path_buf(),
            at: Pos::Line(last),
            msg: format!("{} rows, expected 4 (or 3)", lines.len()),
        })?;
        (t, Pos::Line(1))
    };
    check_rigid(path, at, &t)?;
    Ok(t)
}

/// Writes `t` as text: 4 lines of 4 numbers.
pub fn write_transform(path: impl AsRef<Path>, t: &Transform) -> Result<()> {
    let mut out = String::new();
    push_rows(&mut out, t, 4, " ");
    write_file(path.as_ref(), out.as_bytes())
}
