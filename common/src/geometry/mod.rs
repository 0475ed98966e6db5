//! Geometry: voxel-grid subsampling, kd-tree neighbourhoods, normals and the
//! multi-level KPConv pyramid.
//!
//! Everything here is deterministic: the same points give the same output on any
//! number of threads (parallel work is split per query / per voxel and every result
//! depends only on its own inputs; ties in distance are broken by index).

mod calibrate;
mod eigen3;
mod error;
mod knn;
mod local_frame;
mod near_grid;
mod normals;
mod pyramid;
mod rotation;
mod subset;
mod voxel;

pub use calibrate::{calibrate_neighbor_limits, neighbor_count_limit};
pub use error::GeometryError;
pub use knn::{knn_batch, nearest_batch, radius_neighbors, radius_neighbors_with_tree, KdTree3};
pub use local_frame::{local_frames, to_cylinder, to_frame, LocalFrame};
pub use near_grid::NearGrid;
pub use normals::{
    estimate_normals, estimate_normals_with_tree, normal_of_neighbourhood, NormalConfig,
    NormalOrientation,
};
pub use pyramid::{build_pyramid, NeighborTable, Pyramid, PyramidConfig, PyramidLevel};
pub use rotation::{
    centroid, rotation_angle_axis, search_rotations, so3_sweep, transform_points, turn_about,
    uniform_rotation, yaw_tilt_rotation, SweepRotation,
};
pub use subset::{limit_points, seeded_subset};
pub use voxel::{voxel_downsample, VoxelGrid};

/// Checks that every coordinate is finite and that the count fits `u32` indices
/// (with one index to spare for the shadow point).
pub(crate) fn check_points(points: &[[f32; 3]]) -> Result<(), GeometryError> {
    if points.len() >= u32::MAX as usize {
        return Err(GeometryError::TooManyPoints {
            count: points.len(),
        });
    }
    match points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        Some(index) => Err(GeometryError::NonFinitePoint {
            index,
            point: points[index],
        }),
        None => Ok(()),
    }
}

/// Squared Euclidean distance, summed as kiddo's `SquaredEuclidean` sums it (the same bits;
/// `near_grid::tests` checks).
#[inline]
pub(crate) fn dist2(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
}
