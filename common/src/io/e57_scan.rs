//! E57 (ASTM E2807) scans through the `e57` crate: every point cloud of the file, with its
//! pose applied (so a multi-scan file comes out registered in the file's frame), spherical
//! coordinates converted to Cartesian. Points the file marks invalid come out as NaN, so
//! they are dropped and counted like any other missing return (or refused with `--strict`).
//!
//! The 48-byte file header is checked here first (physical length against the file, XML
//! section inside the file), so a truncated file is reported with its position before the
//! crate allocates anything from a count that may lie.

use std::io::Cursor;
use std::path::Path;

use super::bytes::{need, read_points, MAX_POINTS};
use super::error::{Pos, Result, ScanError};
use crate::PointCloud;

const HEADER: u64 = 48;

fn u64_at(data: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(data[at..at + 8].try_into().expect("8 bytes"))
}

/// Reads the points of an `.e57` file.
pub fn read_e57(path: &Path) -> Result<PointCloud> {
    read_points(path, e57_points)
}

/// The `x y z` of every point of every scan (invalid ones as NaN), before the finite checks.
pub fn e57_points(path: &Path, data: &[u8]) -> Result<Vec<[f64; 3]>> {
    need(path, data, 0, HEADER)?;
    let bad = |at: u64, msg: String| ScanError::BadHeader {
        path: path.to_path_buf(),
        at: Pos::Byte(at),
        msg,
    };
    if &data[..8] != b"ASTM-E57" {
        return Err(bad(0, "not an E57 file (no ASTM-E57 signature)".into()));
    }
    let physical = u64_at(data, 16);
    if physical > data.len() as u64 {
        return Err(ScanError::Truncated {
            path: path.to_path_buf(),
            offset: 0,
            needed: physical,
            available: data.len() as u64,
        });
    }
    let (xml_at, xml_len, page) = (u64_at(data, 24), u64_at(data, 32), u64_at(data, 40));
    if page == 0 || page > physical {
        return Err(bad(40, format!("page size {page}")));
    }
    if xml_at.checked_add(xml_len).is_none_or(|end| end > physical) {
        return Err(bad(
            24,
            format!("XML section at {xml_at} of {xml_len} bytes lies past the file's {physical}"),
        ));
    }
    let lib = |at: Pos, what: &str, e: e57::Error| ScanError::BadData {
        path: path.to_path_buf(),
        at,
        msg: format!("E57 {what}: {e}"),
    };
    let mut reader = e57::E57Reader::new(Cursor::new(data.to_vec()))
        .map_err(|e| lib(Pos::Byte(xml_at), "XML section", e))?;
    let mut out = Vec::new();
    for pc in reader.pointclouds() {
        if pc.records > MAX_POINTS || out.len() as u64 + pc.records > MAX_POINTS {
            return Err(ScanError::AbsurdCount {
                path: path.to_path_buf(),
                at: Pos::Byte(xml_at),
                count: pc.records,
            });
        }
        let points = reader
            .pointcloud_simple(&pc)
            .map_err(|e| lib(Pos::Point(out.len() as u64), "point data", e))?;
        for p in points {
            let at = out.len() as u64;
            let p = p.map_err(|e| lib(Pos::Point(at), "point data", e))?;
            out.push(match p.cartesian {
                e57::CartesianCoordinate::Valid { x, y, z } => [x, y, z],
                _ => [f64::NAN; 3],
            });
        }
    }
    Ok(out)
}
