//! Line-oriented helpers for the text formats (transforms, gt files, poses).

use super::bytes::{parse_num, read_file};
use super::error::{Pos, Result, ScanError};
use crate::Transform;
use std::path::Path;

/// Largest deviation of `R^T R` from the identity accepted as a rotation.
pub const ORTHONORMAL_TOL: f64 = 1e-3;
/// Largest deviation of the last row from `[0 0 0 1]`.
pub const LAST_ROW_TOL: f64 = 1e-6;

/// The non-blank lines of a text file as `(1-based line number, trimmed text)`;
/// lines starting with `#` are comments. Invalid UTF-8 is replaced, so a bad
/// byte surfaces as a [`ScanError::BadNumber`] where a number is expected.
pub fn text_lines(path: &Path) -> Result<Vec<(usize, String)>> {
    let bytes = read_file(path)?;
    Ok(String::from_utf8_lossy(&bytes)
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim().to_string()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
        .collect())
}

/// A list of names, one per line (a dataset's `splits/*.txt`, `eval --scenes`): the
/// trimmed non-blank lines of [`text_lines`], comments skipped.
pub fn read_name_list(path: &Path) -> Result<Vec<String>> {
    Ok(text_lines(path)?.into_iter().map(|(_, l)| l).collect())
}

/// Every token of `text` (split on whitespace and `,`) as a number.
pub fn numbers(path: &Path, line: usize, text: &str) -> Result<Vec<f64>> {
    text.split(|c: char| c.is_whitespace() || c == ',')
        .filter(|t| !t.is_empty())
        .map(|t| parse_num(path, line, t.as_bytes(), "a number"))
        .collect()
}

/// The tokens of `text` parsed as indices.
pub fn indices(path: &Path, line: usize, text: &str) -> Result<Vec<usize>> {
    text.split(|c: char| c.is_whitespace() || c == ',')
        .filter(|t| !t.is_empty())
        .map(|t| parse_num(path, line, t.as_bytes(), "an index"))
        .collect()
}

/// A transform from 12 (3x4) or 16 (4x4) row-major values.
pub fn transform_from_rows(values: &[f64]) -> Option<Transform> {
    let mut t = Transform::identity();
    match values.len() {
        12 | 16 => {
            for (k, v) in values.iter().enumerate() {
                t[(k / 4, k % 4)] = *v;
            }
            Some(t)
        }
        _ => None,
    }
}

/// Fails with [`ScanError::BadTransform`] unless `t` is a finite rigid motion:
/// last row `[0 0 0 1]`, rotation orthonormal with determinant +1.
pub fn check_rigid(path: &Path, at: Pos, t: &Transform) -> Result<()> {
    let fail = |msg: String| {
        Err(ScanError::BadTransform {
            path: path.to_path_buf(),
            at,
            msg,
        })
    };
    if let Some(v) = t.iter().find(|v| !v.is_finite()) {
        return fail(format!("non-finite entry {v}"));
    }
    let last = [t[(3, 0)], t[(3, 1)], t[(3, 2)], t[(3, 3)] - 1.0];
    if last.iter().any(|v| v.abs() > LAST_ROW_TOL) {
        return fail(format!(
            "last row is [{} {} {} {}], expected [0 0 0 1]",
            t[(3, 0)],
            t[(3, 1)],
            t[(3, 2)],
            t[(3, 3)]
        ));
    }
    let r = t.fixed_view::<3, 3>(0, 0);
    let err = (r.transpose() * r - nalgebra::Matrix3::identity())
        .abs()
        .max();
    if err > ORTHONORMAL_TOL {
        return fail(format!(
            "rotation is not orthonormal (|R^T R - I| = {err:.3e})"
        ));
    }
    if r.determinant() < 0.0 {
        return fail("rotation is a reflection (determinant -1)".into());
    }
    Ok(())
}

/// Writes the rows of `t` (the first `rows` of them) as whitespace-separated
/// numbers, one row a line, in the shortest form that reads back exactly.
pub fn push_rows(out: &mut String, t: &Transform, rows: usize, sep: &str) {
    for i in 0..rows {
        let row: Vec<String> = (0..4).map(|j| fmt_num(t[(i, j)])).collect();
        out.push_str(&row.join(sep));
        out.push('\n');
    }
}

/// A number in the shortest text that parses back to the same `f64`: plain
/// decimals for ordinary magnitudes, scientific notation otherwise.
pub fn fmt_num(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 || (1e-4..1e7).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}
