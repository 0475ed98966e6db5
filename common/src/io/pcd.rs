//! PCD reader (PCL's format, v0.5-0.7): `DATA ascii`, `binary` and
//! `binary_compressed` (LZF, see [`super::pcd_lzf`]), any FIELDS / SIZE /
//! TYPE / COUNT layout holding `x y z` (the first value of each; VIEWPOINT
//! is ignored: points are returned as stored). NaN points (PCL's invalid
//! points in organized clouds) are an error like everywhere else.
//!
//! A compact parser of our own rather than `pcd-rs`: that crate reports no
//! byte offsets or lines, and its readers trust the header's POINTS. Here the
//! header is validated and the binary size checked against the file first.

use super::bytes::{
    need, parse_count, parse_num, read_points, scan_header, Scalar, Tokens, MAX_POINTS,
};
use super::error::{Pos, Result, ScanError};
use crate::PointCloud;
use std::path::Path;

use super::pcd_lzf::{read_compressed, BodyLayout, FieldLayout as Field};

#[derive(Clone, Copy, Debug, PartialEq)]
enum Data {
    Ascii,
    Binary,
    Compressed,
}

/// Reads the x y z of a PCD file.
pub fn read_pcd(path: &Path) -> Result<PointCloud> {
    read_points(path, pcd_points)
}

/// The decoded `x y z` of every point, before the finite-value checks of [`read_pcd`].
pub fn pcd_points(path: &Path, data: &[u8]) -> Result<Vec<[f64; 3]>> {
    let bad = |line: usize, msg: String| ScanError::BadHeader {
        path: path.to_path_buf(),
        at: Pos::Line(line),
        msg,
    };
    let mut names: Vec<String> = Vec::new();
    let mut sizes: Vec<usize> = Vec::new();
    let mut types: Vec<(usize, String)> = Vec::new();
    let mut counts: Vec<usize> = Vec::new();
    let (mut width, mut height, mut points) = (None, 1u64, None);
    let mut kind = None;
    let mut lines = 0;
    let start = scan_header(path, data, "DATA line", |h| {
        lines = h.line;
        let mut words = h.text.split_whitespace();
        let Some(key) = words.next() else {
            return Ok(false);
        };
        let rest: Vec<&str> = words.collect();
        let one = || match rest.as_slice() {
            [v] => parse_count(path, h.line, v),
            _ => Err(bad(h.line, format!("{key} takes one value"))),
        };
        match key {
            k if k.starts_with('#') => {}
            "VERSION" | "VIEWPOINT" => {}
            "FIELDS" | "COLUMNS" => names = rest.iter().map(|s| s.to_string()).collect(),
            "SIZE" => {
                sizes = rest
                    .iter()
                    .map(|s| parse_num(path, h.line, s.as_bytes(), "a field size"))
                    .collect::<Result<_>>()?
            }
            "TYPE" => types = rest.iter().map(|s| (h.line, s.to_string())).collect(),
            "COUNT" => {
                counts = rest
                    .iter()
                    .map(|s| parse_count(path, h.line, s).map(|c| c as usize))
                    .collect::<Result<_>>()?
            }
            "WIDTH" => width = Some(one()?),
            "HEIGHT" => height = one()?,
            "POINTS" => points = Some(one()?),
            "DATA" => {
                kind = Some(match rest.as_slice() {
                    ["ascii"] => Data::Ascii,
                    ["binary"] => Data::Binary,
                    ["binary_compressed"] => Data::Compressed,
                    _ => return Err(bad(h.line, format!("unknown DATA {:?}", rest.join(" ")))),
                });
                return Ok(true);
            }
            other => return Err(bad(h.line, format!("unknown header key {other:?}"))),
        }
        Ok(false)
    })?;
    let kind = kind.ok_or_else(|| bad(lines, "no DATA line".into()))?;
    if counts.is_empty() {
        counts = vec![1; names.len()];
    }
    if sizes.len() != names.len() || types.len() != names.len() || counts.len() != names.len() {
        return Err(bad(
            lines,
            "FIELDS, SIZE, TYPE and COUNT differ in length".into(),
        ));
    }
    let mut fields = Vec::with_capacity(names.len());
    for (((name, size), (line, ty)), count) in names.iter().zip(&sizes).zip(&types).zip(&counts) {
        let scalar = field_type(ty, *size).ok_or_else(|| ScanError::UnknownType {
            path: path.to_path_buf(),
            at: Pos::Line(*line),
            ty: format!("{ty} with SIZE {size}"),
        })?;
        if *count == 0 {
            return Err(bad(*line, format!("field {name:?} has COUNT 0")));
        }
        fields.push(Field {
            name: name.clone(),
            scalar,
            count: *count,
        });
    }
    let n = match (points, width) {
        (Some(p), Some(w)) if p != w.saturating_mul(height) => {
            return Err(bad(
                lines,
                format!("POINTS {p} differs from WIDTH {w} x HEIGHT {height}"),
            ))
        }
        (Some(p), _) => p,
        (None, Some(w)) => w.saturating_mul(height),
        (None, None) => return Err(bad(lines, "neither POINTS nor WIDTH".into())),
    };
    if n > MAX_POINTS {
        return Err(ScanError::AbsurdCount {
            path: path.to_path_buf(),
            at: Pos::Line(lines),
            count: n,
        });
    }
    let xyz = ["x", "y", "z"].map(|a| fields.iter().position(|f| f.name == a));
    let [Some(x), Some(y), Some(z)] = xyz else {
        return Err(bad(lines, "FIELDS lack one of x y z".into()));
    };
    let body = BodyLayout {
        path,
        fields: &fields,
        n,
        xyz: [x, y, z],
    };
    let pts = match kind {
        Data::Binary => binary(&body, data, start)?,
        Data::Compressed => read_compressed(&body, data, start)?,
        Data::Ascii => ascii(&body, &data[start..], lines + 1)?,
    };
    Ok(pts)
}

/// PCD TYPE letter + SIZE to a scalar.
fn field_type(ty: &str, size: usize) -> Option<Scalar> {
    Some(match (ty, size) {
        ("F", 4) => Scalar::F32,
        ("F", 8) => Scalar::F64,
        ("I", 1) => Scalar::I8,
        ("I", 2) => Scalar::I16,
        ("I", 4) => Scalar::I32,
        ("I", 8) => Scalar::I64,
        ("U", 1) => Scalar::U8,
        ("U", 2) => Scalar::U16,
        ("U", 4) => Scalar::U32,
        ("U", 8) => Scalar::U64,
        _ => return None,
    })
}

/// `DATA binary`: the points one after another, each its fields in order.
fn binary(layout: &BodyLayout, data: &[u8], start: usize) -> Result<Vec<[f64; 3]>> {
    let (path, fields, n) = (layout.path, layout.fields, layout.n);
    let mut offs = Vec::with_capacity(fields.len());
    let mut stride = 0u64;
    for f in fields {
        offs.push(stride as usize);
        stride += (f.scalar.size() * f.count) as u64;
    }
    let total = n
        .checked_mul(stride)
        .ok_or_else(|| ScanError::AbsurdCount {
            path: path.to_path_buf(),
            at: Pos::Byte(start as u64),
            count: n,
        })?;
    need(path, data, start, total)?;
    let (stride, n) = (stride as usize, n as usize);
    let body = &data[start..start + n * stride];
    let at = layout.xyz.map(|i| (offs[i], fields[i].scalar));
    Ok(body
        .chunks_exact(stride.max(1))
        .map(|row| at.map(|(o, s)| s.get(row, o, false)))
        .collect())
}

/// `DATA ascii`: `text` (from header line `line` on) holds a point a row.
fn ascii(layout: &BodyLayout, text: &[u8], line: usize) -> Result<Vec<[f64; 3]>> {
    let (path, fields, n) = (layout.path, layout.fields, layout.n);
    let mut tok = Tokens::new(text, line);
    let per_row: usize = fields.iter().map(|f| f.count).sum();
    // A row takes at least two bytes a value ("0 "): never reserve more than that allows.
    let cap = n.min((text.len() / (2 * per_row).max(1)) as u64);
    let mut out = Vec::with_capacity(cap as usize);
    for row in 0..n {
        let mut p = [0f64; 3];
        for (i, f) in fields.iter().enumerate() {
            for k in 0..f.count {
                let (line, t) = tok.next_token().ok_or(ScanError::TooFewRows {
                    path: path.to_path_buf(),
                    line: tok.line(),
                    expected: n,
                    found: row,
                })?;
                if k == 0 {
                    if let Some(a) = layout.xyz.iter().position(|&j| j == i) {
                        p[a] = parse_num(path, line, t, "a number")?;
                    }
                }
            }
        }
        out.push(p);
    }
    Ok(out)
}
