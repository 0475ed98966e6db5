//! A cloud's pyramid (`d3former_common::geometry::Pyramid`) as the tensors the
//! backbone consumes, validated once.

use std::sync::Arc;

use candle_core::{DType, Device, Tensor};
use d3former_common::geometry::{NeighborTable, Pyramid, PyramidLevel};

use crate::error::{BackboneError, Result};

/// Coordinate of the shadow (padding) point, as GeoTransformer's `inf = 1e6`.
pub const SHADOW_COORD: f32 = 1e6;

/// A neighbour table plus its tensor forms.
#[derive(Clone, Debug)]
pub struct NeighborIndex {
    pub table: Arc<NeighborTable>,
    /// `[m * k]` u32 support indices (shadow = `num_support`).
    pub flat: Tensor,
    /// `[m]` u32 first (nearest) neighbour of every query.
    pub first: Tensor,
}

impl NeighborIndex {
    pub fn new(table: &NeighborTable, device: &Device) -> Result<Self> {
        let m = table.num_queries;
        if table.indices.len() != m * table.k || table.k == 0 {
            return Err(BackboneError::Pyramid(format!(
                "neighbour table with {} entries for {m} x {}",
                table.indices.len(),
                table.k
            )));
        }
        if let Some(bad) = table
            .indices
            .iter()
            .find(|&&i| i as usize > table.num_support)
        {
            return Err(BackboneError::Pyramid(format!(
                "neighbour index {bad} beyond shadow {}",
                table.num_support
            )));
        }
        let first: Vec<u32> = (0..m).map(|q| table.indices[q * table.k]).collect();
        Ok(Self {
            table: Arc::new(table.clone()),
            flat: Tensor::from_slice(&table.indices, m * table.k, device)?,
            first: Tensor::from_vec(first, m, device)?,
        })
    }

    pub fn num_queries(&self) -> usize {
        self.table.num_queries
    }

    pub fn k(&self) -> usize {
        self.table.k
    }
}

/// One level: points as a slice and as tensors.
#[derive(Clone, Debug)]
pub struct LevelTensors {
    pub points: Arc<Vec<[f32; 3]>>,
    /// `[n, 3]`.
    pub points_t: Tensor,
    /// `[n + 1, 3]`: the points plus the shadow point at `SHADOW_COORD`.
    pub padded_points: Tensor,
    /// Same-level neighbours `[n, k]`.
    pub neighbors: NeighborIndex,
}

/// The backbone's input: every level, subsampling and upsampling table.
///
/// # Shapes
/// `levels[l].points_t: [n_l, 3]`; `subsampling[l]`: queries level `l+1`, support
/// level `l`; `upsampling[l]`: queries level `l`, support level `l+1`.
#[derive(Clone, Debug)]
pub struct PyramidTensors {
    pub levels: Vec<LevelTensors>,
    pub subsampling: Vec<NeighborIndex>,
    pub upsampling: Vec<NeighborIndex>,
}

fn level_tensors(level: &PyramidLevel, device: &Device) -> Result<LevelTensors> {
    let n = level.points.len();
    if n == 0 {
        return Err(BackboneError::Pyramid(
            "a pyramid level has no points".into(),
        ));
    }
    let nb = &level.neighbors;
    if nb.num_queries != n || nb.num_support != n {
        return Err(BackboneError::Pyramid(format!(
            "level with {n} points has a {} x {} neighbour table over {} points",
            nb.num_queries, nb.k, nb.num_support
        )));
    }
    let mut flat: Vec<f32> = level.points.iter().flatten().copied().collect();
    flat.extend([SHADOW_COORD; 3]);
    let padded_points = Tensor::from_vec(flat, (n + 1, 3), device)?.to_dtype(DType::F32)?;
    Ok(LevelTensors {
        points: Arc::new(level.points.clone()),
        points_t: padded_points.narrow(0, 0, n)?,
        padded_points,
        neighbors: NeighborIndex::new(nb, device)?,
    })
}

impl PyramidTensors {
    /// Validates the tables against the level sizes and builds the tensors.
    pub fn new(pyramid: &Pyramid, device: &Device) -> Result<Self> {
        let levels = pyramid
            .levels
            .iter()
            .map(|l| level_tensors(l, device))
            .collect::<Result<Vec<_>>>()?;
        let s = levels.len();
        if pyramid.subsampling.len() + 1 != s || pyramid.upsampling.len() + 1 != s {
            return Err(BackboneError::Pyramid(format!(
                "{s} levels but {} subsampling and {} upsampling tables",
                pyramid.subsampling.len(),
                pyramid.upsampling.len()
            )));
        }
        let mut subsampling = Vec::with_capacity(s.saturating_sub(1));
        let mut upsampling = Vec::with_capacity(s.saturating_sub(1));
        for l in 0..s.saturating_sub(1) {
            let (fine, coarse) = (levels[l].points.len(), levels[l + 1].points.len());
            let (sub, up) = (&pyramid.subsampling[l], &pyramid.upsampling[l]);
            if sub.num_queries != coarse || sub.num_support != fine {
                return Err(BackboneError::Pyramid(format!(
                    "subsampling table {l} does not link {fine} -> {coarse} points"
                )));
            }
            if up.num_queries != fine || up.num_support != coarse {
                return Err(BackboneError::Pyramid(format!(
                    "upsampling table {l} does not link {coarse} -> {fine} points"
                )));
            }
            subsampling.push(NeighborIndex::new(sub, device)?);
            upsampling.push(NeighborIndex::new(up, device)?);
        }
        Ok(Self {
            levels,
            subsampling,
            upsampling,
        })
    }

    pub fn num_levels(&self) -> usize {
        self.levels.len()
    }
}
