//! The 3DMatch ground-truth files: `gt.log`, `gt.info`, `gt_overlap.log`.
//!
//! - `gt.log`: blocks of a header line `i j n` (fragment indices and the number
//!   of fragments in the scene) and 4 lines of the 4x4 matrix that maps fragment
//!   `j` into fragment `i`: target = i, source = j.
//! - `gt.info`: blocks of `i j n` and 6 lines of the 6x6 information matrix
//!   (translation first, then rotation) used by the registration-recall error.
//! - `gt_overlap.log`: one line `i,j,overlap` a pair (commas or whitespace).

use super::bytes::write_file;
use super::error::{Pos, Result, ScanError};
use super::text::{
    check_rigid, fmt_num, indices, numbers, push_rows, text_lines, transform_from_rows,
};
use crate::Transform;
use nalgebra::Matrix6;
use std::path::Path;

/// One registration pair of a 3DMatch scene.
#[derive(Clone, Debug, PartialEq)]
pub struct GtPair {
    /// Fragment `i` of the `i j n` header.
    pub target: usize,
    /// Fragment `j` of the `i j n` header.
    pub source: usize,
    /// `n`: fragments in the scene.
    pub num_fragments: usize,
    /// Maps source points into the target frame.
    pub t_target_source: Transform,
    /// The 6x6 block of `gt.info`, when the file has one for this pair.
    pub info: Option<Matrix6<f64>>,
    /// Overlap ratio from `gt_overlap.log`, when known.
    pub overlap: Option<f64>,
}

/// One `gt.info` block.
#[derive(Clone, Debug, PartialEq)]
pub struct GtInfo {
    pub target: usize,
    pub source: usize,
    pub num_fragments: usize,
    pub info: Matrix6<f64>,
}

/// One `gt_overlap.log` line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GtOverlap {
    pub target: usize,
    pub source: usize,
    pub overlap: f64,
}

/// A parsed block: header `(i, j, n)`, its line, and the matrix values.
type Block = ((usize, usize, usize), usize, Vec<f64>);

/// Splits a gt file into blocks of a header and `rows` rows of `cols` numbers.
fn blocks(path: &Path, rows: usize, cols: usize) -> Result<Vec<Block>> {
    let lines = text_lines(path)?;
    let mut out = Vec::with_capacity(lines.len() / (rows + 1));
    let mut it = lines.iter().peekable();
    while let Some((hline, htext)) = it.next() {
        let head = indices(path, *hline, htext)?;
        let [i, j, n] = head[..] else {
            return Err(ScanError::BadHeader {
                path: path.to_path_buf(),
                at: Pos::Line(*hline),
                msg: format!(
                    "expected a block header `i j n`, found {} values",
                    head.len()
                ),
            });
        };
        let mut values = Vec::with_capacity(rows * cols);
        for found in 0..rows {
            let cut = || ScanError::BlockCutShort {
                path: path.to_path_buf(),
                line: *hline,
                header: htext.clone(),
                expected: rows,
                found,
            };
            // A line with 3 tokens is the next block's header: this block is short.
            let Some((line, text)) = it.next_if(|(_, t)| t.split_whitespace().count() != 3) else {
                return Err(cut());
            };
            let row = numbers(path, *line, text)?;
            if row.len() != cols {
                return Err(ScanError::BadNumber {
                    path: path.to_path_buf(),
                    line: *line,
                    expected: if cols == 4 { "4 numbers" } else { "6 numbers" },
                    token: text.clone(),
                });
            }
            if let Some(v) = row.iter().find(|v| !v.is_finite()) {
                return Err(ScanError::BadNumber {
                    path: path.to_path_buf(),
                    line: *line,
                    expected: "a finite number",
                    token: v.to_string(),
                });
            }
            values.extend(row);
        }
        out.push(((i, j, n), *hline, values));
    }
    Ok(out)
}

/// Reads `gt.log` (pairs with `info` and `overlap` unset).
pub fn read_gt_log(path: impl AsRef<Path>) -> Result<Vec<GtPair>> {
    let path = path.as_ref();
    blocks(path, 4, 4)?
        .into_iter()
        .map(|((i, j, n), line, v)| {
            let t = transform_from_rows(&v).unwrap_or_else(Transform::identity);
            check_rigid(path, Pos::Line(line), &t)?;
            Ok(GtPair {
                target: i,
                source: j,
                num_fragments: n,
                t_target_source: t,
                info: None,
                overlap: None,
            })
        })
        .collect()
}

/// Reads `gt.info`.
pub fn read_gt_info(path: impl AsRef<Path>) -> Result<Vec<GtInfo>> {
    Ok(blocks(path.as_ref(), 6, 6)?
        .into_iter()
        .map(|((i, j, n), _, v)| GtInfo {
            target: i,
            source: j,
            num_fragments: n,
            info: Matrix6::from_row_slice(&v),
        })
        .collect())
}

/// Reads `gt_overlap.log`.
pub fn read_gt_overlap(path: impl AsRef<Path>) -> Result<Vec<GtOverlap>> {
    let path = path.as_ref();
    let mut out = Vec::new();
    for (line, text) in text_lines(path)? {
        let toks: Vec<&str> = text
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|t| !t.is_empty())
            .collect();
        let [a, b, c] = toks[..] else {
            return Err(ScanError::BadNumber {
                path: path.to_path_buf(),
                line,
                expected: "`i,j,overlap`",
                token: text.clone(),
            });
        };
        let ij = indices(path, line, &format!("{a} {b}"))?;
        let overlap = numbers(path, line, c)?[0];
        if !(0.0..=1.0).contains(&overlap) {
            return Err(ScanError::BadNumber {
                path: path.to_path_buf(),
                line,
                expected: "an overlap ratio in [0, 1]",
                token: c.to_string(),
            });
        }
        out.push(GtOverlap {
            target: ij[0],
            source: ij[1],
            overlap,
        });
    }
    Ok(out)
}

fn header(out: &mut String, p: &GtPair) {
    out.push_str(&format!(
        "{}\t{}\t{}\n",
        p.target, p.source, p.num_fragments
    ));
}

/// Writes `gt.log` for `pairs`.
pub fn write_gt_log(path: impl AsRef<Path>, pairs: &[GtPair]) -> Result<()> {
    let mut out = String::new();
    for p in pairs {
        header(&mut out, p);
        push_rows(&mut out, &p.t_target_source, 4, "\t");
    }
    write_file(path.as_ref(), out.as_bytes())
}

/// Writes `gt.info` for the pairs that carry an information matrix.
pub fn write_gt_info(path: impl AsRef<Path>, pairs: &[GtPair]) -> Result<()> {
    let mut out = String::new();
    for p in pairs {
        let Some(info) = &p.info else { continue };
        header(&mut out, p);
        for r in 0..6 {
            let row: Vec<String> = (0..6).map(|c| fmt_num(info[(r, c)])).collect();
            out.push_str(&row.join("\t"));
            out.push('\n');
        }
    }
    write_file(path.as_ref(), out.as_bytes())
}

/// Writes `gt_overlap.log` (`i,j,overlap`) for the pairs with a known overlap.
pub fn write_gt_overlap(path: impl AsRef<Path>, pairs: &[GtPair]) -> Result<()> {
    let mut out = String::new();
    for p in pairs {
        if let Some(o) = p.overlap {
            out.push_str(&format!("{},{},{}\n", p.target, p.source, fmt_num(o)));
        }
    }
    write_file(path.as_ref(), out.as_bytes())
}
