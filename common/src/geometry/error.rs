//! The error type of the geometry module.

use thiserror::Error;

/// What can go wrong building voxel grids, kd-trees, normals and pyramids.
///
/// Every variant names the offending value, and the point index where one point is
/// at fault.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum GeometryError {
    #[error("voxel size must be positive and finite, got {voxel_size_m} m")]
    InvalidVoxelSize { voxel_size_m: f32 },
    #[error("search radius must be positive and finite, got {radius_m} m")]
    InvalidRadius { radius_m: f32 },
    #[error("point {index} has a non-finite coordinate {point:?}")]
    NonFinitePoint { index: usize, point: [f32; 3] },
    #[error("{count} points do not fit u32 indices")]
    TooManyPoints { count: usize },
    #[error("voxel grid of {cells} cells along axis {axis} at voxel size {voxel_size_m} m is too large (max 2^21)")]
    GridTooLarge {
        axis: usize,
        cells: f64,
        voxel_size_m: f32,
    },
    #[error("the point cloud is empty")]
    EmptyCloud,
    #[error("invalid pyramid config: {reason}")]
    InvalidConfig { reason: String },
}
