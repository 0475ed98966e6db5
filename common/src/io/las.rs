//! LAS / LAZ (ASPRS lidar) clouds through the `las` crate (`laz` feature for LAZ): world
//! `x y z` (scale and offset applied) of every point record.
//!
//! The crate reads what the header says and stops quietly at the end of the file, so the
//! point count is checked here: uncompressed data must hold `count x record length` bytes
//! from the header's `offset to point data` before anything is allocated, and points are
//! read in batches, so a header that lies about its count costs no more memory than the
//! file. Errors name the file and a byte offset (header, point data) or a point index (LAZ).

use std::io::Cursor;
use std::path::Path;

use super::bytes::{finish, need, read_file, MAX_POINTS};
use super::error::{Pos, Result, ScanError};
use crate::PointCloud;

/// Smallest LAS header (versions 1.0-1.2: 227 bytes).
const MIN_HEADER: u64 = 227;
/// Points decoded per batch.
const BATCH: u64 = 1 << 20;

/// Reads the points of a `.las` / `.laz` file.
pub fn read_las(path: &Path) -> Result<PointCloud> {
    let data = read_file(path)?;
    finish(path, las_points(path, &data)?)
}

/// The world `x y z` of every point, before the finite-value checks.
pub fn las_points(path: &Path, data: &[u8]) -> Result<Vec<[f64; 3]>> {
    need(path, data, 0, MIN_HEADER)?;
    if &data[..4] != b"LASF" {
        return Err(ScanError::BadHeader {
            path: path.to_path_buf(),
            at: Pos::Byte(0),
            msg: "not a LAS file (no LASF signature)".into(),
        });
    }
    // Header size: u16 at byte 94; offset to point data: u32 at byte 96 (every version).
    let header_size = u16::from_le_bytes([data[94], data[95]]) as u64;
    need(path, data, 0, header_size)?;
    let start = u32::from_le_bytes(data[96..100].try_into().expect("4 bytes")) as usize;
    need(path, data, 0, start as u64)?;
    let compressed = data[104] & 0x80 != 0;
    let mut reader =
        las::Reader::new(Cursor::new(data.to_vec())).map_err(|e| match compressed {
            // The LAZ reader reads its chunk table (at the end) when it opens.
            true => ScanError::BadData {
                path: path.to_path_buf(),
                at: Pos::Byte(start as u64),
                msg: format!("LAZ data (cut or damaged?): {e}"),
            },
            false => ScanError::BadHeader {
                path: path.to_path_buf(),
                at: Pos::Byte(0),
                msg: e.to_string(),
            },
        })?;
    let header = reader.header().clone();
    let count = header.number_of_points();
    if count > MAX_POINTS {
        return Err(ScanError::AbsurdCount {
            path: path.to_path_buf(),
            at: Pos::Byte(107),
            count,
        });
    }
    let record = header.point_format().len() as u64;
    if !header.point_format().is_compressed {
        need(path, data, start, count.saturating_mul(record))?;
    }
    let mut out = Vec::with_capacity(count.min(BATCH) as usize);
    while (out.len() as u64) < count {
        let at = out.len() as u64;
        let batch = reader
            .read_points(BATCH.min(count - at))
            .map_err(|e| ScanError::BadData {
                path: path.to_path_buf(),
                at: Pos::Point(at),
                msg: format!("LAS point data: {e}"),
            })?;
        if batch.is_empty() {
            return Err(ScanError::Truncated {
                path: path.to_path_buf(),
                offset: start as u64,
                needed: count * record,
                available: data.len().saturating_sub(start) as u64,
            });
        }
        out.extend(
            batch
                .x()
                .zip(batch.y())
                .zip(batch.z())
                .map(|((x, y), z)| [x, y, z]),
        );
    }
    Ok(out)
}
