//! PLY reader: ascii, binary little / big endian; `vertex` x y z of any scalar
//! type (float / double in practice), every other property and element skipped,
//! list properties walked (in the vertex element too).
//!
//! A compact parser of our own rather than `ply-rs-bw`: that crate builds
//! per-vertex property maps (slow for large clouds) and reports neither byte
//! offsets nor header lines, and it sizes buffers from the header count. Here
//! the header is parsed first, every binary count is checked against the file
//! length before anything is allocated, and ASCII capacity is bounded by the
//! bytes that remain.

use super::bytes::{need, parse_num, read_points, Scalar, Tokens};
use super::error::{Pos, Result, ScanError};
use super::ply_header::{parse_header, Element, PlyFormat, PropKind};
use crate::PointCloud;
use std::path::Path;

/// Reads the vertices of a PLY file.
pub fn read_ply(path: &Path) -> Result<PointCloud> {
    read_points(path, ply_points)
}

/// The decoded `x y z` of every point, before the finite-value checks of [`read_ply`].
pub fn ply_points(path: &Path, data: &[u8]) -> Result<Vec<[f64; 3]>> {
    let h = parse_header(path, data)?;
    let vi = h
        .elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or_else(|| ScanError::BadHeader {
            path: path.to_path_buf(),
            at: Pos::Line(h.lines),
            msg: "no `vertex` element".into(),
        })?;
    let xyz = xyz_props(path, &h.elements[vi])?;
    let points = match h.format {
        PlyFormat::Ascii => {
            let mut tok = Tokens::new(&data[h.data_start..], h.lines + 1);
            for el in &h.elements[..vi] {
                ascii_rows(path, &mut tok, el, None)?;
            }
            let mut out = Vec::new();
            ascii_rows(path, &mut tok, &h.elements[vi], Some((xyz, &mut out)))?;
            out
        }
        f => {
            let big = f == PlyFormat::BinaryBigEndian;
            let mut off = h.data_start;
            for el in &h.elements[..vi] {
                off = binary_rows(path, data, off, el, big, None)?;
            }
            let mut out = Vec::new();
            binary_rows(path, data, off, &h.elements[vi], big, Some((xyz, &mut out)))?;
            out
        }
    };
    Ok(points)
}

/// Indices of the x, y, z properties, which must be scalars.
fn xyz_props(path: &Path, el: &Element) -> Result<[usize; 3]> {
    let mut idx = [0usize; 3];
    for (a, name) in ["x", "y", "z"].iter().enumerate() {
        let i = el
            .props
            .iter()
            .position(|p| p.name == *name)
            .ok_or_else(|| ScanError::BadHeader {
                path: path.to_path_buf(),
                at: Pos::Line(el.line),
                msg: format!("vertex element has no `{name}` property"),
            })?;
        if let PropKind::List { .. } = el.props[i].kind {
            return Err(ScanError::Unsupported {
                path: path.to_path_buf(),
                at: Pos::Line(el.props[i].line),
                what: format!("`{name}` declared as a list property"),
            });
        }
        idx[a] = i;
    }
    Ok(idx)
}

/// Where decoded points go: the x y z property indices and the output.
type Sink<'a> = Option<([usize; 3], &'a mut Vec<[f64; 3]>)>;

/// Walks the binary rows of `el` from `off`; collects x y z into `sink`.
/// Returns the offset after the element.
fn binary_rows(
    path: &Path,
    data: &[u8],
    mut off: usize,
    el: &Element,
    big: bool,
    mut sink: Sink<'_>,
) -> Result<usize> {
    if let Some(stride) = el.fixed_stride() {
        // One check covers the whole element: the count is then known to be real.
        let total = el.count * stride as u64;
        need(path, data, off, total)?;
        if let Some((xyz, out)) = sink {
            let mut at = [0usize; 3];
            for a in 0..3 {
                at[a] = prop_offset(el, xyz[a]);
            }
            let kinds = xyz.map(|i| scalar_of(el, i));
            out.reserve_exact(el.count as usize);
            for row in data[off..off + total as usize].chunks_exact(stride.max(1)) {
                out.push([0, 1, 2].map(|a| kinds[a].get(row, at[a], big)));
            }
        }
        return Ok(off + total as usize);
    }
    let min_row = el.min_stride().max(1);
    let remaining = data.len().saturating_sub(off);
    if let Some((_, out)) = sink.as_mut() {
        out.reserve(el.count.min((remaining / min_row) as u64) as usize);
    }
    for _ in 0..el.count {
        let mut p = [0f64; 3];
        for (i, prop) in el.props.iter().enumerate() {
            match prop.kind {
                PropKind::Scalar(s) => {
                    need(path, data, off, s.size() as u64)?;
                    if let Some((xyz, _)) = &sink {
                        if let Some(a) = xyz.iter().position(|&k| k == i) {
                            p[a] = s.get(data, off, big);
                        }
                    }
                    off += s.size();
                }
                PropKind::List { count, item } => {
                    need(path, data, off, count.size() as u64)?;
                    let n = count.get(data, off, big);
                    if n < 0.0 {
                        return Err(ScanError::BadHeader {
                            path: path.to_path_buf(),
                            at: Pos::Byte(off as u64),
                            msg: format!("negative list length {n} for `{}`", prop.name),
                        });
                    }
                    off += count.size();
                    let bytes = n as u64 * item.size() as u64;
                    need(path, data, off, bytes)?;
                    off += bytes as usize;
                }
            }
        }
        if let Some((_, out)) = sink.as_mut() {
            out.push(p);
        }
    }
    Ok(off)
}

fn prop_offset(el: &Element, i: usize) -> usize {
    el.props[..i]
        .iter()
        .map(|p| match p.kind {
            PropKind::Scalar(s) => s.size(),
            PropKind::List { count, .. } => count.size(),
        })
        .sum()
}

fn scalar_of(el: &Element, i: usize) -> Scalar {
    match el.props[i].kind {
        PropKind::Scalar(s) => s,
        PropKind::List { count, .. } => count,
    }
}

/// Walks the ASCII rows of `el`; collects x y z into `sink`.
fn ascii_rows(path: &Path, tok: &mut Tokens<'_>, el: &Element, mut sink: Sink<'_>) -> Result<()> {
    if el.props.is_empty() {
        return Ok(()); // rows without properties take no tokens
    }
    if let Some((_, out)) = sink.as_mut() {
        // A row takes at least two bytes a property ("0 "): never reserve more.
        let min_row = (2 * el.props.len()).max(1);
        out.reserve(el.count.min((tok.remaining() / min_row) as u64) as usize);
    }
    let cut = |tok: &Tokens<'_>, found: u64| ScanError::TooFewRows {
        path: path.to_path_buf(),
        line: tok.line(),
        expected: el.count,
        found,
    };
    for row in 0..el.count {
        let mut p = [0f64; 3];
        for (i, prop) in el.props.iter().enumerate() {
            let (line, t) = tok.next_token().ok_or_else(|| cut(tok, row))?;
            match prop.kind {
                PropKind::Scalar(_) => {
                    if let Some((xyz, _)) = &sink {
                        if let Some(a) = xyz.iter().position(|&k| k == i) {
                            p[a] = parse_num(path, line, t, "a number")?;
                        }
                    }
                }
                PropKind::List { .. } => {
                    let n: u64 = parse_num(path, line, t, "a list length")?;
                    for _ in 0..n {
                        tok.next_token().ok_or_else(|| cut(tok, row))?;
                    }
                }
            }
        }
        if let Some((_, out)) = sink.as_mut() {
            out.push(p);
        }
    }
    Ok(())
}
