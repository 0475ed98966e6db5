//! Text clouds as Open3D reads them: `.xyz` (`x y z`), `.xyzn` (`x y z nx ny nz`), `.txt`
//! (read as `.xyz`) and `.pts` (a first line with the point count, then `x y z [intensity]
//! [r g b]`). One point a line; values separated by whitespace or commas; the first three
//! are x y z and the rest is ignored; blank lines and `#` comments are skipped.
//!
//! Stricter than Open3D, which skips a line it cannot parse: here that line is a
//! [`ScanError::BadNumber`] naming it, so a damaged file does not pass for a smaller cloud.

use super::bytes::{parse_count, parse_num, read_points};
use super::error::{Pos, Result, ScanError};
use crate::PointCloud;
use std::path::Path;

/// Reads a `.xyz` / `.xyzn` / `.txt` / `.pts` cloud (`pts`: whether a count line comes first).
pub fn read_xyz_text(path: &Path, pts: bool) -> Result<PointCloud> {
    read_points(path, |p, d| xyz_text_points(p, d, pts))
}

/// The `x y z` of every line, before the finite-value checks.
pub fn xyz_text_points(path: &Path, data: &[u8], pts: bool) -> Result<Vec<[f64; 3]>> {
    let text = String::from_utf8_lossy(data);
    let mut rows = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let expected = if pts {
        let Some((line, first)) = rows.next() else {
            return Err(ScanError::NoPoints {
                path: path.to_path_buf(),
            });
        };
        Some((line, parse_count(path, line, first)?))
    } else {
        None
    };
    let mut out = Vec::new();
    let mut last_line = expected.map_or(0, |(l, _)| l);
    for (line, row) in rows {
        last_line = line;
        let mut tokens = row
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|t| !t.is_empty());
        let mut p = [0.0f64; 3];
        for v in &mut p {
            let tok = tokens.next().ok_or_else(|| ScanError::BadNumber {
                path: path.to_path_buf(),
                line,
                expected: "three numbers x y z",
                token: row.to_string(),
            })?;
            *v = parse_num(path, line, tok.as_bytes(), "a number")?;
        }
        out.push(p);
    }
    if let Some((count_line, n)) = expected {
        if (out.len() as u64) < n {
            return Err(ScanError::TooFewRows {
                path: path.to_path_buf(),
                line: last_line,
                expected: n,
                found: out.len() as u64,
            });
        }
        if out.len() as u64 > n {
            return Err(ScanError::BadHeader {
                path: path.to_path_buf(),
                at: Pos::Line(count_line),
                msg: format!("count line says {n} points, the file holds {}", out.len()),
            });
        }
    }
    Ok(out)
}
