//! Scan readers and writers, transform files and benchmark layouts.
//!
//! Every reader loads the whole file into memory and parses slices of it, so a
//! header count is checked against the bytes actually there before anything is
//! allocated. All errors are [`ScanError`]s naming the file and a position.
//!
//! | format | read | write |
//! |---|---|---|
//! | PLY ascii / binary LE / binary BE | [`read_ply`] | [`write_ply`], [`write_ply_rgb`] |
//! | NPY `(N, 3)` f4 / f8 | [`read_npy_cloud`] | [`write_npy_cloud`] |
//! | PCD ascii / binary / binary_compressed | [`read_pcd`] | — |
//! | KITTI velodyne `.bin` | [`read_velodyne`] | [`write_velodyne`] |
//! | transform 4x4 text / `.npy` | [`read_transform`] | [`write_transform`] |
//! | 3DMatch `gt.log` / `gt.info` / `gt_overlap.log` | [`read_gt_log`] ... | [`write_gt_log`] ... |
//!
//! Benchmark layouts: [`ThreeDMatchBenchmark`] (3DMatch / 3DLoMatch) and
//! [`KittiBenchmark`]. [`read_cloud`] picks the reader by extension.

mod bytes;
mod error;
pub mod gt_files;
pub mod kitti;
pub mod npy;
pub mod pcd;
pub mod pcd_lzf;
pub mod ply;
pub mod ply_header;
pub mod ply_write;
pub mod text;
pub mod threedmatch;
pub mod transform;
pub mod velodyne;

#[cfg(test)]
mod tests;

pub use bytes::{HEADER_LIMIT, MAX_POINTS};
pub use error::{Pos, Result, ScanError};
pub use gt_files::{
    read_gt_info, read_gt_log, read_gt_overlap, write_gt_info, write_gt_log, write_gt_overlap, GtInfo,
    GtOverlap, GtPair,
};
pub use kitti::{KittiBenchmark, KittiPair, KittiPairId};
pub use npy::{read_npy, read_npy_cloud, write_npy_cloud, write_npy_f64, NpyArray};
pub use pcd::read_pcd;
pub use ply::read_ply;
pub use ply_write::{write_ply, write_ply_rgb};
pub use text::check_rigid;
pub use threedmatch::{Scene, ThreeDMatchBenchmark};
pub use transform::{read_transform, write_transform};
pub use velodyne::{read_velodyne, write_velodyne};

use crate::PointCloud;
use std::path::Path;

/// Reads a point cloud, choosing the format by extension: `.ply`, `.pcd`, `.bin`
/// (KITTI velodyne), `.npy` (case-insensitive).
pub fn read_cloud(path: impl AsRef<Path>) -> Result<PointCloud> {
    let path = path.as_ref();
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    match ext.as_str() {
        "ply" => read_ply(path),
        "npy" => read_npy_cloud(path),
        "pcd" => read_pcd(path),
        "bin" => read_velodyne(path),
        _ => Err(ScanError::UnknownExtension {
            path: path.to_path_buf(),
            ext,
        }),
    }
}
