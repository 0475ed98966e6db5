//! The KPConv-FPN preprocessing pyramid (docs/method.md §4).
//!
//! Stage `i` holds the input voxelised at `init_voxel_size * 2^i` (stage 0 is the
//! voxelised input itself). Every stage has radius neighbours; consecutive stages
//! are linked by subsampling (queries = stage i+1, support = stage i, radius r_i) and
//! upsampling (queries = stage i, support = stage i+1, radius 2 r_i) tables.

use serde::{Deserialize, Serialize};

use super::{knn::radius_neighbors_with_tree, voxel_downsample, GeometryError, KdTree3};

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

    /// The table turned around: for every support point `j`, the entries `q k + s` that
    /// name it, ascending, as `entries[start[j]..start[j + 1]]` (padding left out). What a
    /// gather's backward walks so that every gradient row belongs to one task and is summed
    /// in a fixed order.
    ///
    /// # Shapes
    /// `start`: `[num_support + 1]`; `entries`: the non-padding entries.
    pub fn entries_by_support(&self) -> (Vec<usize>, Vec<u32>) {
        let n = self.num_support;
        let mut start = vec![0usize; n + 1];
        for &j in &self.indices {
            if (j as usize) < n {
                start[j as usize + 1] += 1;
            }
        }
        for j in 0..n {
            start[j + 1] += start[j];
        }
        let mut fill = start.clone();
        let mut entries = vec![0u32; start[n]];
        for (e, &j) in self.indices.iter().enumerate() {
            if (j as usize) < n {
                entries[fill[j as usize]] = e as u32;
                fill[j as usize] += 1;
            }
        }
        (start, entries)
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

/// Pyramid parameters of a preset (docs/method.md §4).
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

impl PyramidConfig {
    /// GeoTransformer-size KITTI preset: 5 stages, voxel 0.3 m, radius 1.275 m
    /// (4.25 v), sigma 0.6 m (2 v).
    ///
    /// The neighbour limits come from [`calibrate_neighbor_limits`](super::calibrate_neighbor_limits)
    /// (keep 0.8) on the LiDAR pair in `shared/data/real/lidar-urban-pair` (two
    /// ~69k-point urban sweeps); see the test `kitti_limits_match_calibration`.
    pub fn kitti() -> Self {
        Self {
            num_stages: 5,
            init_voxel_size: 0.3,
            init_radius: 1.275,
            init_sigma: 0.6,
            neighbor_limits: KITTI_LIMITS.to_vec(),
        }
    }

    /// Checks stage count, limit count and that sizes are positive and finite.
    pub fn validate(&self) -> Result<(), GeometryError> {
        let bad = |reason: String| Err(GeometryError::InvalidConfig { reason });
        if self.num_stages == 0 {
            return bad("num_stages must be >= 1".into());
        }
        if self.neighbor_limits.len() != self.num_stages {
            return bad(format!(
                "{} neighbour limits for {} stages",
                self.neighbor_limits.len(),
                self.num_stages
            ));
        }
        if !(self.init_voxel_size > 0.0 && self.init_voxel_size.is_finite()) {
            return Err(GeometryError::InvalidVoxelSize {
                voxel_size_m: self.init_voxel_size,
            });
        }
        if !(self.init_radius > 0.0 && self.init_radius.is_finite()) {
            return Err(GeometryError::InvalidRadius {
                radius_m: self.init_radius,
            });
        }
        Ok(())
    }

    /// `(voxel, radius, sigma)` of stage `i`: the init values times `2^i`.
    pub fn stage_sizes(&self, i: usize) -> (f32, f32, f32) {
        let s = (1u64 << i) as f32;
        (
            self.init_voxel_size * s,
            self.init_radius * s,
            self.init_sigma * s,
        )
    }
}

/// See [`PyramidConfig::kitti`].
/// Calibrated (keep 0.8) on both sweeps of `lidar-urban-pair` (69,792 + 69,088 points).
/// For comparison the same calibration on the 3DMatch pair `redkitchen 0-6` gives
/// `[36, 35, 36, 37]` against GeoTransformer's published `[38, 36, 36, 38]`.
pub(crate) const KITTI_LIMITS: [usize; 5] = [61, 75, 91, 71, 68];

/// The per-stage points: stage 0 = `points` voxelised at `init_voxel_size`, stage i =
/// stage i-1 voxelised at `init_voxel_size * 2^i`.
pub(crate) fn stage_points(
    points: &[[f32; 3]],
    cfg: &PyramidConfig,
) -> Result<Vec<Vec<[f32; 3]>>, GeometryError> {
    let mut stages: Vec<Vec<[f32; 3]>> = Vec::with_capacity(cfg.num_stages);
    for i in 0..cfg.num_stages {
        let (voxel, _, _) = cfg.stage_sizes(i);
        let prev = stages.last().map(|s| s.as_slice()).unwrap_or(points);
        stages.push(voxel_downsample(prev, voxel)?.points);
    }
    Ok(stages)
}

/// Builds the pyramid of one raw cloud, exactly as GeoTransformer's
/// `precompute_data_stack_mode` (docs/method.md §4).
///
/// # Shapes
/// `points`: `[n, 3]` raw points -> levels `[n_i, 3]` with neighbours `[n_i, l_i]`;
/// `subsampling[i]`: `[n_{i+1}, l_i]` into level i; `upsampling[i]`: `[n_i, l_{i+1}]`
/// into level i+1 (`l_i` = `neighbor_limits[i]`). Rows are nearest first and padded
/// with the support size (shadow index).
///
/// # Errors
/// An invalid config, an empty cloud, non-finite points.
pub fn build_pyramid(points: &[[f32; 3]], cfg: &PyramidConfig) -> Result<Pyramid, GeometryError> {
    cfg.validate()?;
    if points.is_empty() {
        return Err(GeometryError::EmptyCloud);
    }
    let stages = stage_points(points, cfg)?;
    let trees = stages
        .iter()
        .map(|s| KdTree3::new(s))
        .collect::<Result<Vec<_>, _>>()?;
    let n = cfg.num_stages;
    let mut levels = Vec::with_capacity(n);
    let mut subsampling = Vec::with_capacity(n.saturating_sub(1));
    let mut upsampling = Vec::with_capacity(n.saturating_sub(1));
    for i in 0..n {
        let (voxel_size, radius, sigma) = cfg.stage_sizes(i);
        let limit = cfg.neighbor_limits[i];
        let neighbors = radius_neighbors_with_tree(&trees[i], &stages[i], radius, limit)?;
        if i + 1 < n {
            subsampling.push(radius_neighbors_with_tree(
                &trees[i],
                &stages[i + 1],
                radius,
                limit,
            )?);
            upsampling.push(radius_neighbors_with_tree(
                &trees[i + 1],
                &stages[i],
                2.0 * radius,
                cfg.neighbor_limits[i + 1],
            )?);
        }
        levels.push(PyramidLevel {
            points: stages[i].clone(),
            voxel_size,
            radius,
            sigma,
            neighbors,
        });
    }
    Ok(Pyramid {
        levels,
        subsampling,
        upsampling,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::dist2;

    /// An 8 x 8 x 8 grid of spacing 1 at cell centres 0.5 .. 7.5, voxel 1: stage 0 =
    /// 512 points, stage 1 (voxel 2) = 64 at 1, 3, 5, 7, stage 2 (voxel 4) = 8 at 2, 6.
    fn grid_pyramid() -> (Vec<[f32; 3]>, Pyramid) {
        let pts: Vec<[f32; 3]> = (0..512)
            .map(|i| {
                [
                    (i % 8) as f32 + 0.5,
                    ((i / 8) % 8) as f32 + 0.5,
                    (i / 64) as f32 + 0.5,
                ]
            })
            .collect();
        let cfg = PyramidConfig {
            num_stages: 3,
            init_voxel_size: 1.0,
            init_radius: 1.1,
            init_sigma: 1.0,
            neighbor_limits: vec![8, 8, 9],
        };
        let p = build_pyramid(&pts, &cfg).unwrap();
        (pts, p)
    }

    #[test]
    fn grid_counts_sizes_and_shapes() {
        let (_, p) = grid_pyramid();
        let n: Vec<usize> = p.levels.iter().map(|l| l.points.len()).collect();
        assert_eq!(n, vec![512, 64, 8]);
        assert_eq!(p.levels[1].voxel_size, 2.0);
        assert_eq!((p.levels[2].radius, p.levels[2].sigma), (4.4, 4.0));
        assert!(p.levels[1]
            .points
            .iter()
            .all(|q| q.iter().all(|c| [1.0, 3.0, 5.0, 7.0].contains(c))));
        assert!(p.levels[2]
            .points
            .iter()
            .all(|q| q.iter().all(|c| [2.0, 6.0].contains(c))));
        assert_eq!((p.subsampling.len(), p.upsampling.len()), (2, 2));
        let s = &p.subsampling[0];
        assert_eq!((s.num_queries, s.k, s.num_support), (64, 8, 512));
        let u = &p.upsampling[1];
        assert_eq!((u.num_queries, u.k, u.num_support), (64, 9, 8));
    }

    #[test]
    fn neighbour_rows_are_sorted_and_padded_with_shadow() {
        let (_, p) = grid_pyramid();
        for l in &p.levels {
            let t = &l.neighbors;
            assert_eq!(t.num_support, l.points.len());
            for i in 0..t.num_queries {
                let row = t.row(i);
                // The point itself first, then its <= 6 face neighbours at one spacing.
                assert_eq!(row[0] as usize, i);
                let real: Vec<u32> = row.iter().copied().filter(|&j| j != t.shadow()).collect();
                assert!((4..=7).contains(&real.len()), "{row:?}");
                assert!(row[real.len()..].iter().all(|&j| j == t.shadow()));
                let d: Vec<f32> = real
                    .iter()
                    .map(|&j| dist2(&l.points[i], &l.points[j as usize]))
                    .collect();
                assert!(d.windows(2).all(|w| w[0] <= w[1]));
                // Equal distances come in increasing index order.
                assert!(real[1..].windows(2).all(|w| w[0] < w[1]));
            }
        }
        // An interior point of stage 0: 7 neighbours + 1 shadow.
        let i = 1 + 8 + 64;
        assert_eq!(
            p.levels[0].neighbors.row(i),
            &[73, 9, 65, 72, 74, 81, 137, 512]
        );
    }

    #[test]
    fn subsampling_and_upsampling_link_the_right_points() {
        let (_, p) = grid_pyramid();
        // Every coarse point of stage 1 has its 8 fine children at sqrt(0.75) < 1.1,
        // the next fine points are at sqrt(2.75): exactly 8, no padding.
        let s = &p.subsampling[0];
        for q in 0..s.num_queries {
            let c = p.levels[1].points[q];
            for &j in s.row(q) {
                assert!(dist2(&c, &p.levels[0].points[j as usize]) < 0.76);
            }
        }
        // Upsampling: the first neighbour is the nearest coarse point (brute force).
        for (i, fine) in p.levels.iter().enumerate().take(2) {
            let coarse = &p.levels[i + 1].points;
            let u = &p.upsampling[i];
            for (q, f) in fine.points.iter().enumerate() {
                let best = (0..coarse.len())
                    .min_by(|&a, &b| {
                        dist2(f, &coarse[a])
                            .total_cmp(&dist2(f, &coarse[b]))
                            .then(a.cmp(&b))
                    })
                    .unwrap();
                assert_eq!(u.row(q)[0] as usize, best);
            }
        }
    }

    #[test]
    fn configs_are_checked() {
        let pts = [[0.0f32; 3]];
        let mut cfg = PyramidConfig::threedmatch();
        cfg.neighbor_limits.pop();
        assert!(matches!(
            build_pyramid(&pts, &cfg),
            Err(GeometryError::InvalidConfig { .. })
        ));
        assert_eq!(
            build_pyramid(&[], &PyramidConfig::threedmatch()),
            Err(GeometryError::EmptyCloud)
        );
        let k = PyramidConfig::kitti();
        assert_eq!((k.num_stages, k.neighbor_limits.len()), (5, 5));
        assert!(k.validate().is_ok());
        // A single point: every table has one real entry or only shadows.
        let p = build_pyramid(&pts, &PyramidConfig::threedmatch()).unwrap();
        assert_eq!(
            p.levels[3].neighbors.row(0),
            &[
                0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1,
                1, 1, 1, 1, 1, 1, 1, 1, 1, 1
            ]
        );
    }
}
