//! Low-level helpers shared by the readers: whole-file reads, header lines,
//! scalar decoding, ASCII tokens and the final point checks.

use super::error::{Pos, Result, ScanError};
use crate::PointCloud;
use std::path::Path;

/// Longest header any reader accepts (PLY, PCD, NPY).
pub const HEADER_LIMIT: usize = 64 * 1024;

/// Most points a single file may declare; larger counts are reported as absurd
/// before any size arithmetic or allocation.
pub const MAX_POINTS: u64 = 1 << 32;

/// Reads the whole file into memory (the data is then known to be there).
pub fn read_file(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| ScanError::io(path, e))
}

/// Writes `bytes` to `path` in one call.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).map_err(|e| ScanError::io(path, e))
}

/// Fails with [`ScanError::Truncated`] unless `data` holds `needed` bytes from `offset`.
pub fn need(path: &Path, data: &[u8], offset: usize, needed: u64) -> Result<()> {
    let available = data.len().saturating_sub(offset) as u64;
    if needed > available {
        return Err(ScanError::Truncated {
            path: path.to_path_buf(),
            offset: offset as u64,
            needed,
            available,
        });
    }
    Ok(())
}

/// One line of a text header: its 1-based number and its text (no line ending).
pub struct HeaderLine<'a> {
    pub line: usize,
    pub text: &'a str,
}

/// Splits the start of `data` into header lines, never looking past
/// [`HEADER_LIMIT`] bytes. Calls `on_line` until it returns `Ok(true)` (end of
/// header) and returns the offset where the data begins.
pub fn scan_header<'a>(
    path: &Path,
    data: &'a [u8],
    expected_end: &'static str,
    mut on_line: impl FnMut(&HeaderLine<'a>) -> Result<bool>,
) -> Result<usize> {
    let window = &data[..data.len().min(HEADER_LIMIT)];
    let mut start = 0;
    let mut line = 0;
    loop {
        line += 1;
        let Some(nl) = window[start..].iter().position(|&b| b == b'\n') else {
            if data.len() > HEADER_LIMIT {
                return Err(ScanError::HeaderTooLarge {
                    path: path.to_path_buf(),
                    limit: HEADER_LIMIT,
                });
            }
            return Err(ScanError::HeaderUnterminated {
                path: path.to_path_buf(),
                at: Pos::Line(line),
                expected: expected_end,
            });
        };
        let raw = &window[start..start + nl];
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        let text = std::str::from_utf8(raw).map_err(|_| ScanError::BadHeader {
            path: path.to_path_buf(),
            at: Pos::Line(line),
            msg: "header line is not UTF-8 text".into(),
        })?;
        let end = start + nl + 1;
        if on_line(&HeaderLine { line, text })? {
            return Ok(end);
        }
        start = end;
    }
}

/// Scalar storage types of PLY properties, PCD fields and NPY arrays.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    /// IEEE half precision (numpy `f2`).
    F16,
    F32,
    F64,
}

impl Scalar {
    /// Size of one value in bytes.
    pub fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 | Scalar::F16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::I64 | Scalar::U64 | Scalar::F64 => 8,
        }
    }

    /// Decodes one value at `b[off..off + size]` (the caller checked the bounds).
    #[inline]
    pub fn get(self, b: &[u8], off: usize, big_endian: bool) -> f64 {
        let n = self.size();
        let mut a = [0u8; 8];
        a[..n].copy_from_slice(&b[off..off + n]);
        if big_endian {
            a[..n].reverse();
        }
        match self {
            Scalar::I8 => a[0] as i8 as f64,
            Scalar::U8 => a[0] as f64,
            Scalar::I16 => i16::from_le_bytes([a[0], a[1]]) as f64,
            Scalar::U16 => u16::from_le_bytes([a[0], a[1]]) as f64,
            Scalar::F16 => half_to_f64(u16::from_le_bytes([a[0], a[1]])),
            Scalar::I32 => i32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            Scalar::U32 => u32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            Scalar::F32 => f32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            Scalar::I64 => i64::from_le_bytes(a) as f64,
            Scalar::U64 => u64::from_le_bytes(a) as f64,
            Scalar::F64 => f64::from_le_bytes(a),
        }
    }
}

/// An IEEE 754 binary16 value (sign, 5-bit exponent, 10-bit fraction) as `f64`.
pub fn half_to_f64(h: u16) -> f64 {
    let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = ((h >> 10) & 0x1f) as i32;
    let frac = (h & 0x3ff) as f64;
    match exp {
        0 => sign * frac * 2f64.powi(-24),
        31 if frac == 0.0 => sign * f64::INFINITY,
        31 => f64::NAN,
        e => sign * (1.0 + frac / 1024.0) * 2f64.powi(e - 15),
    }
}

/// Whitespace-separated tokens of ASCII data, with 1-based line numbers.
pub struct Tokens<'a> {
    data: &'a [u8],
    pos: usize,
    cur: usize,
    line: usize,
}

impl<'a> Tokens<'a> {
    /// Tokens of `data`, whose first byte lies on line `first_line`.
    pub fn new(data: &'a [u8], first_line: usize) -> Self {
        Self {
            data,
            pos: 0,
            cur: first_line,
            line: first_line,
        }
    }

    /// Line of the most recent token (the first line before any token).
    pub fn line(&self) -> usize {
        self.line
    }

    /// Bytes not yet consumed.
    pub fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    /// The next token and its line, or `None` at the end of the data.
    pub fn next_token(&mut self) -> Option<(usize, &'a [u8])> {
        while self.pos < self.data.len() && self.data[self.pos].is_ascii_whitespace() {
            if self.data[self.pos] == b'\n' {
                self.cur += 1;
            }
            self.pos += 1;
        }
        if self.pos == self.data.len() {
            return None;
        }
        let start = self.pos;
        while self.pos < self.data.len() && !self.data[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        self.line = self.cur;
        Some((self.cur, &self.data[start..self.pos]))
    }
}

/// Parses an ASCII token as a number (`what` names the expectation in errors).
pub fn parse_num<T: std::str::FromStr>(
    path: &Path,
    line: usize,
    tok: &[u8],
    what: &'static str,
) -> Result<T> {
    std::str::from_utf8(tok)
        .ok()
        .and_then(|s| s.parse::<T>().ok())
        .ok_or_else(|| ScanError::BadNumber {
            path: path.to_path_buf(),
            line,
            expected: what,
            token: String::from_utf8_lossy(tok).into_owned(),
        })
}

/// Parses a header count, rejecting values above [`MAX_POINTS`] as absurd.
pub fn parse_count(path: &Path, line: usize, tok: &str) -> Result<u64> {
    let count: u64 = parse_num(path, line, tok.as_bytes(), "a count")?;
    if count > MAX_POINTS {
        return Err(ScanError::AbsurdCount {
            path: path.to_path_buf(),
            at: Pos::Line(line),
            count,
        });
    }
    Ok(count)
}

/// Like [`finish`], but points with a NaN / infinite coordinate (or one beyond `f32`
/// range) are dropped instead of failing (organised and sensor clouds mark missing
/// returns that way); returns the cloud and how many points were dropped. `strict`: [`finish`].
pub fn finish_lenient(
    path: &Path,
    xyz: Vec<[f64; 3]>,
    strict: bool,
) -> Result<(PointCloud, usize)> {
    if strict {
        return finish(path, xyz).map(|c| (c, 0));
    }
    let total = xyz.len();
    let points: Vec<[f32; 3]> = xyz
        .iter()
        .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
        .filter(|q| q.iter().all(|v| v.is_finite()))
        .collect();
    if points.is_empty() {
        return Err(ScanError::NoPoints {
            path: path.to_path_buf(),
        });
    }
    let dropped = total - points.len();
    Ok((PointCloud::new(points), dropped))
}

/// Reads `path` and decodes it with `points` (a format's `*_points`), then [`finish`]es the
/// cloud: the one body of every `read_*` of a cloud format, so that all reject alike.
pub fn read_points(
    path: &Path,
    points: impl FnOnce(&Path, &[u8]) -> Result<Vec<[f64; 3]>>,
) -> Result<PointCloud> {
    let data = read_file(path)?;
    finish(path, points(path, &data)?)
}

/// Turns decoded `f64` points into a cloud, rejecting empty and non-finite input.
pub fn finish(path: &Path, xyz: Vec<[f64; 3]>) -> Result<PointCloud> {
    if xyz.is_empty() {
        return Err(ScanError::NoPoints {
            path: path.to_path_buf(),
        });
    }
    let mut points = Vec::with_capacity(xyz.len());
    for (index, p) in xyz.iter().enumerate() {
        let q = [p[0] as f32, p[1] as f32, p[2] as f32];
        if let Some(&bad) = q.iter().find(|v| !v.is_finite()) {
            let value = p
                .iter()
                .copied()
                .find(|v| !v.is_finite())
                .unwrap_or(bad as f64);
            return Err(ScanError::NonFinite {
                path: path.to_path_buf(),
                index,
                value,
            });
        }
        points.push(q);
    }
    Ok(PointCloud::new(points))
}
