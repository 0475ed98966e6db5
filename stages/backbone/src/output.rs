//! What the backbone hands to the next stages.

use candle_core::Tensor;
use d3former_common::geometry::NeighborTable;

/// One cloud's backbone output.
///
/// # Shapes
/// - `superpoints: [n_s]`, `superpoint_feats: [n_s, c_s]` (coarsest level,
///   `c_s = BackboneConfig::superpoint_dim()`),
/// - `dense_points: [n_d]`, `dense_feats: [n_d, c_d]` (level `dense_level`,
///   `c_d = output_dim`),
/// - `level_points[l]: [n_l]` every pyramid level, finest first,
/// - `superpoint_neighbors: [n_s, k]` same-level radius neighbours of the superpoints
///   (padded with the shadow index `n_s`).
#[derive(Clone, Debug)]
pub struct BackboneOutput {
    pub superpoints: Vec<[f32; 3]>,
    pub superpoint_feats: Tensor,
    pub dense_points: Vec<[f32; 3]>,
    pub dense_feats: Tensor,
    pub level_points: Vec<Vec<[f32; 3]>>,
    pub superpoint_neighbors: NeighborTable,
    pub superpoint_level: usize,
    pub dense_level: usize,
}
