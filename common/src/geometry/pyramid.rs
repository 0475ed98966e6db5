//! The KPConv-FPN preprocessing pyramid (DESIGN.md §4).
//!
//! Stage `i` holds the input voxelised at `init_voxel_size * 2^i` (stage 0 is the
//! voxelised input itself). Every stage has radius neighbours; consecutive stages
//! are linked by subsampling (queries = stage i+1, support = stage i, radius r_i) and
//! upsampling (queries = stage i, support = stage i+1, radius 2 r_i) tables.

use serde::{Deserialize, Serialize};

/// A padded neighbour table `[num_queries, k]`, row-major.
///
/// Each row lists support indices sorted by distance (nearest first), truncated to
/// `k`. Short rows are padded with the *shadow* index `num_support`, which the
/// model maps to a far-away point with zero features.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NeighborTable {
    /// `[num_queries * k]` support indices; `num_support` marks padding.
    pub indices: Vec<u32>,
    pub num_queries: usize,
    pub k: usize,
    pub num_support: usize,
}

impl NeighborTable {
    /// The `k` entries of query `i` (padding included).
    pub fn row(&self, i: usize) -> &[u32] {
        &self.indices[i * self.k..(i + 1) * self.k]
    }

    /// The shadow (padding) index.
    pub fn shadow(&self) -> u32 {
        self.num_support as u32
    }
}

/// One stage of the pyramid.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PyramidLevel {
    /// `[n_i, 3]` voxel barycentres of this stage.
    pub points: Vec<[f32; 3]>,
    pub voxel_size: f32,
    /// Radius of this stage's KPConv neighbourhood (`init_radius * 2^i`).
    pub radius: f32,
    /// Kernel-point influence sigma (`init_sigma * 2^i`).
    pub sigma: f32,
    /// Same-level radius neighbours `[n_i, limit_i]`.
    pub neighbors: NeighborTable,
}

/// The whole pyramid of one cloud.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pyramid {
    /// `num_stages` levels, finest first.
    pub levels: Vec<PyramidLevel>,
    /// `num_stages - 1` tables: `subsampling[i]` has queries = level i+1, support = level i.
    pub subsampling: Vec<NeighborTable>,
    /// `num_stages - 1` tables: `upsampling[i]` has queries = level i, support = level i+1.
    pub upsampling: Vec<NeighborTable>,
}

/// Pyramid parameters of a preset (DESIGN.md §4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PyramidConfig {
    pub num_stages: usize,
    pub init_voxel_size: f32,
    pub init_radius: f32,
    pub init_sigma: f32,
    /// Per-stage neighbour limits (`num_stages` entries).
    pub neighbor_limits: Vec<usize>,
}

impl PyramidConfig {
    /// GeoTransformer's 3DMatch preset.
    pub fn threedmatch() -> Self {
        Self {
            num_stages: 4,
            init_voxel_size: 0.025,
            init_radius: 0.0625,
            init_sigma: 0.05,
            neighbor_limits: vec![38, 36, 36, 38],
        }
    }
}
