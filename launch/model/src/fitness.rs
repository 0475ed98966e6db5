//! Open3D's `RegistrationResult` numbers for a finished registration: `fitness` and
//! `inlier_rmse`, as `open3d.pipelines.registration.evaluate_registration` computes them.
//!
//! Every source point is moved by `T_target_source`; its nearest target point is a
//! correspondence when it lies strictly within `threshold_m`. `fitness` = correspondences /
//! source points, `inlier_rmse_m` = RMSE of those correspondences' distances (0 when there
//! are none). Unlike the estimator's `inliers`, these look at the whole clouds, not at the
//! feature matches, so they say how much of the source the pose actually lays onto the target.

use d3former_common::geometry::{KdTree3, NearGrid};
use d3former_common::{PointCloud, Transform};
use rayon::prelude::*;
use serde::Serialize;

/// `fitness`, `inlier_rmse_m` and the distance threshold they were computed with.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Fitness {
    /// Fraction of source points with a target point within the threshold after alignment.
    pub fitness: f64,
    /// RMSE (metres) over those source points' nearest-target distances.
    pub inlier_rmse_m: f64,
    /// The correspondence distance threshold (Open3D's `max_correspondence_distance`).
    pub threshold_m: f64,
}

/// A target cloud indexed for one threshold: the nearest target point within it.
///
/// A [`NearGrid`] (cells of the threshold's size: 2.8x faster than the kd-tree's nearest
/// on the real LiDAR pair, `cargo bench -p d3former-common --bench nearest`); a kd-tree
/// for a cloud the grid refuses (a coordinate more than 2^30 thresholds from the origin).
/// Both give the same squared distances, bit for bit.
pub enum TargetIndex {
    Grid(NearGrid),
    Tree(KdTree3, f64),
}

impl TargetIndex {
    pub fn new(target: &PointCloud, threshold_m: f64) -> anyhow::Result<Self> {
        match NearGrid::new(&target.points, threshold_m) {
            Ok(grid) => Ok(TargetIndex::Grid(grid)),
            Err(_) => Ok(TargetIndex::Tree(
                KdTree3::new(&target.points).map_err(|e| anyhow::anyhow!("target kd-tree: {e}"))?,
                threshold_m,
            )),
        }
    }

    pub fn threshold_m(&self) -> f64 {
        match self {
            TargetIndex::Grid(g) => g.radius_m(),
            TargetIndex::Tree(_, t) => *t,
        }
    }

    /// The squared distance from `q` to its nearest target point, when that is within the
    /// threshold (`d2 < threshold^2` in `f64`).
    fn nearest_d2(&self, q: &[f32; 3]) -> Option<f32> {
        match self {
            TargetIndex::Grid(g) => g.nearest_d2(q),
            TargetIndex::Tree(tree, t) => tree
                .nearest(q)
                .map(|(d2, _)| d2)
                .filter(|&d2| (d2 as f64) < t * t),
        }
    }
}

/// Evaluates `t` (source -> target) against the indexed target cloud, at the index's
/// threshold.
///
/// # Shapes
/// `source`: `[n, 3]`; `target`: the index of `[m, 3]` target points.
pub fn evaluate_fitness(source: &PointCloud, target: &TargetIndex, t: &Transform) -> Fitness {
    let moved = source.transformed(t);
    let within: Vec<Option<f32>> = moved
        .points
        .par_iter()
        .map(|q| target.nearest_d2(q))
        .collect();
    let (mut count, mut sum2) = (0usize, 0.0f64);
    // Summed in order in f64, so the numbers do not depend on the thread count.
    for d2 in within.into_iter().flatten() {
        count += 1;
        sum2 += d2 as f64;
    }
    let n = source.len().max(1) as f64;
    Fitness {
        fitness: count as f64 / n,
        inlier_rmse_m: if count == 0 {
            0.0
        } else {
            (sum2 / count as f64).sqrt()
        },
        threshold_m: target.threshold_m(),
    }
}

/// [`evaluate_fitness`] indexing the target first.
pub fn evaluate_clouds(
    source: &PointCloud,
    target: &PointCloud,
    t: &Transform,
    threshold_m: f64,
) -> anyhow::Result<Fitness> {
    Ok(evaluate_fitness(
        source,
        &TargetIndex::new(target, threshold_m)?,
        t,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_and_the_kd_tree_give_the_same_fitness_bits() {
        // A dense cluster and a sparse spread (every 7th point), turned and shifted a little.
        let pts = |seed: u32| -> Vec<[f32; 3]> {
            (0..4000u32)
                .map(|i| {
                    let h = |k: u32| {
                        let x = (i.wrapping_mul(2654435761) ^ (k + seed).wrapping_mul(40503))
                            .wrapping_mul(2246822519);
                        (x >> 8) as f32 / (1u32 << 24) as f32 - 0.5
                    };
                    let s = if i % 7 == 0 { 8.0 } else { 0.3 };
                    [h(1) * s, h(2) * s, h(3) * s]
                })
                .collect()
        };
        let (source, target) = (PointCloud::new(pts(0)), PointCloud::new(pts(9)));
        let mut t = Transform::identity();
        t[(0, 1)] = -0.05;
        t[(1, 0)] = 0.05;
        t[(0, 3)] = 0.02;
        for threshold in [0.6, 0.05, 0.01] {
            let grid = TargetIndex::new(&target, threshold).unwrap();
            assert!(matches!(grid, TargetIndex::Grid(_)));
            let tree = TargetIndex::Tree(KdTree3::new(&target.points).unwrap(), threshold);
            let (a, b) = (
                evaluate_fitness(&source, &grid, &t),
                evaluate_fitness(&source, &tree, &t),
            );
            assert!(a.fitness > 0.0 && a.fitness < 1.0, "{a:?}");
            assert_eq!(
                (
                    a.fitness.to_bits(),
                    a.inlier_rmse_m.to_bits(),
                    a.threshold_m
                ),
                (
                    b.fitness.to_bits(),
                    b.inlier_rmse_m.to_bits(),
                    b.threshold_m
                )
            );
        }
        // A cloud the grid refuses (a point 3e8 m out) is indexed by the kd-tree.
        let far = PointCloud::new(vec![[0.0, 0.0, 0.0], [0.0, 0.0, 3e8]]);
        assert!(matches!(
            TargetIndex::new(&far, 0.1).unwrap(),
            TargetIndex::Tree(..)
        ));
        let f = evaluate_clouds(&far, &far, &Transform::identity(), 0.1).unwrap();
        assert_eq!(f.fitness, 1.0);
    }

    #[test]
    fn fitness_counts_source_points_within_the_threshold_after_alignment() {
        // Target: 4 points on a line; source: the same points shifted by 1 m in x, plus one
        // point far away. With the true shift, 4 of 5 source points land exactly.
        let target = PointCloud::new(vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [3.0, 0.0, 0.0],
        ]);
        let source = PointCloud::new(vec![
            [-1.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [2.0, 50.0, 0.0],
        ]);
        let mut t = Transform::identity();
        t[(0, 3)] = 1.0;
        let f = evaluate_clouds(&source, &target, &t, 0.05).unwrap();
        assert_eq!(f.fitness, 0.8);
        assert_eq!(f.inlier_rmse_m, 0.0);
        // Off by 3 cm in y: still within 5 cm, RMSE 3 cm.
        t[(1, 3)] = 0.03;
        let f = evaluate_clouds(&source, &target, &t, 0.05).unwrap();
        assert_eq!(f.fitness, 0.8);
        assert!((f.inlier_rmse_m - 0.03).abs() < 1e-6, "{f:?}");
        // Off by 10 cm: nothing within 5 cm.
        t[(1, 3)] = 0.1;
        let f = evaluate_clouds(&source, &target, &t, 0.05).unwrap();
        assert_eq!((f.fitness, f.inlier_rmse_m), (0.0, 0.0));
    }
}
