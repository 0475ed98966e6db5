//! `DATA binary_compressed` PCD bodies: `u32 compressed_size`,
//! `u32 uncompressed_size` (little-endian), then LZF data that decodes to the
//! fields one after another (all x, then all y, ...), PCL's layout; padding
//! fields named `_` take no space there.
//!
//! The LZF decoder is written here (a dozen lines; the format of Marc
//! Lehmann's liblzf) so that every bound is checked and every error has an
//! offset. The header's uncompressed size is checked against what the
//! compressed bytes present can possibly produce before the output is
//! allocated.

use super::bytes::{need, Scalar};
use super::error::{Result, ScanError};
use std::path::Path;

/// Most output bytes one input byte of LZF can produce (a 3-byte back
/// reference yields at most 264 bytes).
const MAX_RATIO: u64 = 88;

/// One PCD field as the compressed reader needs it.
pub struct FieldLayout {
    pub name: String,
    pub scalar: Scalar,
    pub count: usize,
}

/// A PCD body as its header describes it: the file it is in, the fields of a point in
/// order, how many points, and which fields (indices) hold x, y and z. The body readers of
/// every DATA kind take this one value.
#[derive(Clone, Copy)]
pub struct BodyLayout<'a> {
    pub path: &'a Path,
    pub fields: &'a [FieldLayout],
    pub n: u64,
    pub xyz: [usize; 3],
}

/// Decodes the x y z of the points `layout` describes from the compressed body at `start`.
pub fn read_compressed(layout: &BodyLayout, data: &[u8], start: usize) -> Result<Vec<[f64; 3]>> {
    let BodyLayout {
        path,
        fields,
        n,
        xyz,
    } = *layout;
    let corrupt = |offset: usize, msg: String| ScanError::CorruptData {
        path: path.to_path_buf(),
        offset: offset as u64,
        msg,
    };
    need(path, data, start, 8)?;
    let word =
        |o: usize| u32::from_le_bytes([data[o], data[o + 1], data[o + 2], data[o + 3]]) as u64;
    let (compressed, uncompressed) = (word(start), word(start + 4));
    need(path, data, start + 8, compressed)?;
    // Byte offset of each field's block, skipping `_` padding fields.
    let mut block = vec![0u64; fields.len()];
    let mut row = 0u64;
    for (i, f) in fields.iter().enumerate() {
        block[i] = row;
        if f.name != "_" {
            row += (f.scalar.size() * f.count) as u64;
        }
    }
    let expected = n.saturating_mul(row);
    if uncompressed != expected {
        return Err(corrupt(
            start + 4,
            format!("uncompressed size {uncompressed}, POINTS x row size is {expected}"),
        ));
    }
    if expected > compressed.saturating_mul(MAX_RATIO) {
        return Err(corrupt(
            start,
            format!("{compressed} compressed bytes cannot hold {expected} bytes"),
        ));
    }
    let input = &data[start + 8..start + 8 + compressed as usize];
    let out = lzf_decompress(input, expected as usize)
        .map_err(|(at, msg)| corrupt(start + 8 + at, msg))?;
    let n = n as usize;
    let at = xyz.map(|i| {
        (
            block[i] as usize * n,
            fields[i].scalar,
            fields[i].scalar.size() * fields[i].count,
        )
    });
    Ok((0..n)
        .map(|k| at.map(|(b, s, step)| s.get(&out, b + k * step, false)))
        .collect())
}

/// Decodes LZF `input` into exactly `out_len` bytes; errors carry the input offset.
pub fn lzf_decompress(
    input: &[u8],
    out_len: usize,
) -> std::result::Result<Vec<u8>, (usize, String)> {
    let mut out = Vec::with_capacity(out_len);
    let mut ip = 0;
    while ip < input.len() {
        let op_at = ip;
        let ctrl = input[ip] as usize;
        ip += 1;
        if ctrl < 32 {
            let len = ctrl + 1;
            if ip + len > input.len() {
                return Err((op_at, format!("literal run of {len} bytes past the end")));
            }
            if out.len() + len > out_len {
                return Err((op_at, "output longer than the header says".into()));
            }
            out.extend_from_slice(&input[ip..ip + len]);
            ip += len;
        } else {
            let mut len = ctrl >> 5;
            if len == 7 {
                len += *input
                    .get(ip)
                    .ok_or((op_at, "back reference cut short".to_string()))?
                    as usize;
                ip += 1;
            }
            let low = *input
                .get(ip)
                .ok_or((op_at, "back reference cut short".to_string()))?
                as usize;
            ip += 1;
            let dist = ((ctrl & 0x1f) << 8) + low + 1;
            len += 2;
            if dist > out.len() {
                return Err((
                    op_at,
                    format!("back reference {dist} bytes before the start"),
                ));
            }
            if out.len() + len > out_len {
                return Err((op_at, "output longer than the header says".into()));
            }
            let from = out.len() - dist;
            for k in 0..len {
                let b = out[from + k];
                out.push(b);
            }
        }
    }
    if out.len() != out_len {
        return Err((
            input.len(),
            format!("decoded {} bytes, header says {out_len}", out.len()),
        ));
    }
    Ok(out)
}
