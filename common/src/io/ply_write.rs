//! PLY writer: binary little-endian float32 x y z, optionally with uchar RGB.

use super::bytes::write_file;
use super::error::{Result, ScanError};
use crate::PointCloud;
use std::path::Path;

/// Writes `cloud` as binary little-endian PLY with float32 `x y z`.
pub fn write_ply(path: &Path, cloud: &PointCloud) -> Result<()> {
    let mut out = header(cloud.len(), false).into_bytes();
    out.reserve(cloud.len() * 12);
    for v in cloud.as_flat() {
        out.extend_from_slice(&v.to_le_bytes());
    }
    write_file(path, &out)
}

/// Writes `cloud` with one `red green blue` (uchar) colour per point.
pub fn write_ply_rgb(path: &Path, cloud: &PointCloud, colors: &[[u8; 3]]) -> Result<()> {
    if colors.len() != cloud.len() {
        return Err(ScanError::BadInput {
            path: path.to_path_buf(),
            msg: format!("{} colours for {} points", colors.len(), cloud.len()),
        });
    }
    let mut out = header(cloud.len(), true).into_bytes();
    out.reserve(cloud.len() * 15);
    for (p, c) in cloud.points.iter().zip(colors) {
        for v in p {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(c);
    }
    write_file(path, &out)
}

fn header(n: usize, rgb: bool) -> String {
    let mut h = format!(
        "ply\nformat binary_little_endian 1.0\ncomment written by d3former\n\
         element vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"
    );
    if rgb {
        h.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    h.push_str("end_header\n");
    h
}
