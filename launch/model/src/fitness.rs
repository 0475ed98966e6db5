//! Open3D's `RegistrationResult` numbers for a finished registration: `fitness` and
//! `inlier_rmse`, as `open3d.pipelines.registration.evaluate_registration` computes them.
//!
//! Every source point is moved by `T_target_source`; its nearest target point is a
//! correspondence when it lies strictly within `threshold_m`. `fitness` = correspondences /
//! source points, `inlier_rmse_m` = RMSE of those correspondences' distances (0 when there
//! are none). Unlike the estimator's `inliers`, these look at the whole clouds, not at the
//! feature matches, so they say how much of the source the pose actually lays onto the target.

use d3former_common::geometry::{nearest_batch, KdTree3};
use d3former_common::{PointCloud, Transform};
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

/// Evaluates `t` (source -> target) against a kd-tree of the target cloud.
///
/// # Shapes
/// `source`: `[n, 3]`; `target`: the tree of `[m, 3]` target points.
pub fn evaluate_fitness(
    source: &PointCloud,
    target: &KdTree3,
    t: &Transform,
    threshold_m: f64,
) -> Fitness {
    let moved = source.transformed(t);
    let nearest = nearest_batch(target, &moved.points);
    let thr2 = threshold_m * threshold_m;
    let (mut count, mut sum2) = (0usize, 0.0f64);
    // Summed in order in f64, so the numbers do not depend on the thread count.
    for &(d2, _) in &nearest {
        let d2 = d2 as f64;
        if d2 < thr2 {
            count += 1;
            sum2 += d2;
        }
    }
    let n = source.len().max(1) as f64;
    Fitness {
        fitness: count as f64 / n,
        inlier_rmse_m: if count == 0 {
            0.0
        } else {
            (sum2 / count as f64).sqrt()
        },
        threshold_m,
    }
}

/// [`evaluate_fitness`] building the target's kd-tree first.
pub fn evaluate_clouds(
    source: &PointCloud,
    target: &PointCloud,
    t: &Transform,
    threshold_m: f64,
) -> anyhow::Result<Fitness> {
    let tree = KdTree3::new(&target.points).map_err(|e| anyhow::anyhow!("target kd-tree: {e}"))?;
    Ok(evaluate_fitness(source, &tree, t, threshold_m))
}

#[cfg(test)]
mod tests {
    use super::*;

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
