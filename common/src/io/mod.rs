//! Scan readers and writers, transform files and benchmark layouts.
//!
//! Every reader loads the whole file into memory and parses slices of it, so a
//! header count is checked against the bytes actually there before anything is
//! allocated. All errors are [`ScanError`]s naming the file and a position.
//!
//! | format | read | write |
//! |---|---|---|
//! | PLY ascii / binary LE / binary BE | [`read_ply`] | [`write_ply`], [`write_ply_rgb`] |
//! | NPY `(N, >= 3)` any float / integer dtype | [`read_npy_cloud`] | [`write_npy_cloud`] (`(N, 3)` f4) |
//! | `.xyz` / `.xyzn` / `.txt` / `.pts` text | [`read_xyz_text`] | — |
//! | LAS / LAZ | [`read_las`] | — |
//! | E57 | [`read_e57`] | — |
//! | PCD ascii / binary / binary_compressed | [`read_pcd`] | — |
//! | KITTI velodyne `.bin` | [`read_velodyne`] | [`write_velodyne`] |
//! | transform 4x4 text / `.npy` | [`read_transform`] | [`write_transform`] |
//! | 3DMatch `gt.log` / `gt.info` / `gt_overlap.log` | [`read_gt_log`] ... | [`write_gt_log`] ... |
//!
//! Benchmark layouts: [`ThreeDMatchBenchmark`] (3DMatch / 3DLoMatch) and
//! [`KittiBenchmark`]. [`read_cloud`] picks the reader by extension.

mod bytes;
mod e57_scan;
mod error;
mod gt_files;
mod kitti;
mod las;
mod npy;
mod pcd;
mod pcd_lzf;
mod ply;
mod ply_header;
mod ply_write;
mod text;
mod threedmatch;
mod transform;
mod velodyne;
mod xyz_text;

#[cfg(test)]
mod tests;

pub use bytes::{finish_lenient, Scalar, HEADER_LIMIT, MAX_POINTS};
pub use e57_scan::read_e57;
pub use error::{Pos, Result, ScanError};
pub use gt_files::{
    read_gt_info, read_gt_log, read_gt_overlap, write_gt_info, write_gt_log, write_gt_overlap,
    GtInfo, GtOverlap, GtPair,
};
pub use kitti::{
    read_calib_tr, read_pairs, read_poses, write_pairs, write_poses, KittiBenchmark, KittiPair,
    KittiPairId,
};
pub use las::read_las;
pub use npy::{read_npy, read_npy_cloud, write_npy_cloud, write_npy_f64, NpyArray};
pub use pcd::read_pcd;
pub use ply::read_ply;
pub use ply_write::{write_ply, write_ply_rgb};
pub use text::{check_rigid, read_name_list};
pub use threedmatch::{Scene, ThreeDMatchBenchmark};
pub use transform::{read_transform, write_transform};
pub use velodyne::{read_velodyne, write_velodyne};
pub use xyz_text::read_xyz_text;

use crate::PointCloud;
use std::path::Path;

/// Scan extensions [`read_cloud`] reads (lower case).
pub const CLOUD_EXTENSIONS: [&str; 11] = [
    "ply", "pcd", "bin", "npy", "xyz", "xyzn", "pts", "txt", "las", "laz", "e57",
];

/// How [`read_cloud_with`] treats points with a NaN / infinite coordinate.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CloudReadOptions {
    /// Fail with [`ScanError::NonFinite`] (what [`read_cloud`] does) instead of dropping them.
    pub strict: bool,
}

/// A cloud as read, with how many non-finite points were dropped from it.
#[derive(Clone, Debug)]
pub struct LoadedCloud {
    pub cloud: PointCloud,
    pub dropped_non_finite: usize,
}

/// Reads a point cloud, choosing the format by extension (case-insensitive, see
/// [`CLOUD_EXTENSIONS`]); any point with a NaN / infinite coordinate is an error.
pub fn read_cloud(path: impl AsRef<Path>) -> Result<PointCloud> {
    read_cloud_with(path, CloudReadOptions { strict: true }).map(|l| l.cloud)
}

/// [`read_cloud`], but NaN / infinite points are dropped and counted unless `opts.strict`
/// (organised and sensor clouds mark missing returns that way, as PCL and Open3D expect).
pub fn read_cloud_with(path: impl AsRef<Path>, opts: CloudReadOptions) -> Result<LoadedCloud> {
    let path = path.as_ref();
    cloud_extension(path)?;
    let data = bytes::read_file(path)?;
    parse_cloud(path, &data, opts)
}

/// The lower-case extension of `path`, one of [`CLOUD_EXTENSIONS`].
fn cloud_extension(path: &Path) -> Result<String> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    if !CLOUD_EXTENSIONS.contains(&ext.as_str()) {
        return Err(ScanError::UnknownExtension {
            path: path.to_path_buf(),
            ext,
        });
    }
    Ok(ext)
}

/// [`read_cloud_with`] on the bytes of a file: `path` chooses the format by its extension
/// and names the file in errors; nothing is read from disk.
pub fn parse_cloud(path: &Path, data: &[u8], opts: CloudReadOptions) -> Result<LoadedCloud> {
    let xyz = match cloud_extension(path)?.as_str() {
        "ply" => ply::ply_points(path, data)?,
        "npy" => npy::npy_points(path, data)?,
        "pcd" => pcd::pcd_points(path, data)?,
        "bin" => velodyne::velodyne_points(path, data)?,
        "pts" => xyz_text::xyz_text_points(path, data, true)?,
        "las" | "laz" => las::las_points(path, data)?,
        "e57" => e57_scan::e57_points(path, data)?,
        _ => xyz_text::xyz_text_points(path, data, false)?,
    };
    let (cloud, dropped_non_finite) = bytes::finish_lenient(path, xyz, opts.strict)?;
    Ok(LoadedCloud {
        cloud,
        dropped_non_finite,
    })
}
