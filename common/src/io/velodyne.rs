//! KITTI velodyne scans: a flat array of `x y z intensity` float32
//! little-endian records (16 bytes each), no header.

use super::bytes::{need, read_points, write_file};
use super::error::Result;
use crate::PointCloud;
use std::path::Path;

const RECORD: usize = 16;

/// Reads the x y z of a velodyne `.bin` (intensity dropped).
pub fn read_velodyne(path: &Path) -> Result<PointCloud> {
    read_points(path, velodyne_points)
}

/// The decoded `x y z` of every point, before the finite-value checks of [`read_velodyne`].
pub fn velodyne_points(path: &Path, data: &[u8]) -> Result<Vec<[f64; 3]>> {
    let tail = data.len() % RECORD;
    if tail != 0 {
        // The last record is cut: report where it starts and what it lacks.
        need(path, data, data.len() - tail, RECORD as u64)?;
    }
    let f = |r: &[u8], o: usize| f32::from_le_bytes([r[o], r[o + 1], r[o + 2], r[o + 3]]) as f64;
    let xyz = data
        .chunks_exact(RECORD)
        .map(|r| [f(r, 0), f(r, 4), f(r, 8)])
        .collect();
    Ok(xyz)
}

/// Writes a velodyne `.bin`; `intensity` (one per point) defaults to 0.
pub fn write_velodyne(path: &Path, cloud: &PointCloud, intensity: Option<&[f32]>) -> Result<()> {
    if let Some(i) = intensity {
        if i.len() != cloud.len() {
            return Err(super::ScanError::BadInput {
                path: path.to_path_buf(),
                msg: format!("{} intensities for {} points", i.len(), cloud.len()),
            });
        }
    }
    let mut out = Vec::with_capacity(cloud.len() * RECORD);
    for (k, p) in cloud.points.iter().enumerate() {
        let w = intensity.map_or(0.0, |i| i[k]);
        for v in [p[0], p[1], p[2], w] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    write_file(path, &out)
}
