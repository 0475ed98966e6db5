//! Pair ground truth: overlap ratio and the 3DMatch information matrix.
//!
//! Overlap (the convention of 3DMatch / Predator / GeoTransformer): the fraction
//! of source points that, mapped by `T_target_source`, lie within 3.75 cm
//! (`OVERLAP_RADIUS_M`, 1.5 voxels) of a target point.
//!
//! Information matrix (as the 3DMatch toolbox writes `gt.info`): over the
//! overlapping source points `p` (in the target frame, at most 5000, taken at an
//! even stride), `Sigma = sum_p G_p^T G_p` with `G_p = [I_3 | -[p]_x]`. Then
//! `e^T Sigma e / Sigma[0,0]` with `e = (t, w)` is the mean of `|t + w x p|^2`:
//! the mean squared point displacement under a small motion `(t, w)`. The 3DMatch
//! metric plugs `w = q_xyz` (half the rotation vector) into it, exactly as for
//! the official `gt.info` files (whose rotation columns carry `p`, not `2 p`:
//! checked against the redkitchen files in `shared/data/real`).

use d3former_common::cloud::transform_point;
use d3former_common::geometry::KdTree3;
use d3former_common::Transform;
use nalgebra::Matrix6;

/// Overlap radius (m): 1.5 x the 2.5 cm voxel.
pub const OVERLAP_RADIUS_M: f32 = 0.0375;
/// At most this many overlapping points enter `gt.info` (as the toolbox).
pub const INFO_MAX_POINTS: usize = 5000;

/// The source points (mapped into the target frame) that have a target point
/// within `radius_m`.
///
/// # Shapes
/// `source`: `[n, 3]`; result: `[k, 3]`, k <= n, in source order.
pub fn overlapping_points(
    target: &KdTree3,
    source: &[[f32; 3]],
    t_target_source: &Transform,
    radius_m: f32,
) -> Vec<[f32; 3]> {
    let r2 = radius_m * radius_m;
    source
        .iter()
        .map(|p| transform_point(t_target_source, p))
        .filter(|q| target.nearest(q).is_some_and(|(d2, _)| d2 <= r2))
        .collect()
}

/// Fraction of `source` points within `radius_m` of `target` under the GT (0 for an empty source).
pub fn overlap_ratio(
    target: &KdTree3,
    source: &[[f32; 3]],
    t_target_source: &Transform,
    radius_m: f32,
) -> f64 {
    if source.is_empty() {
        return 0.0;
    }
    overlapping_points(target, source, t_target_source, radius_m).len() as f64 / source.len() as f64
}

/// The 6x6 information matrix of the overlapping points (in the target frame).
pub fn info_matrix(overlap: &[[f32; 3]]) -> Matrix6<f64> {
    let n = overlap.len();
    let take = n.min(INFO_MAX_POINTS);
    let mut sigma = Matrix6::zeros();
    for k in 0..take {
        let p = overlap[k * n / take];
        let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
        // G = [I | -[p]x], rows: [1 0 0 0 z -y], [0 1 0 -z 0 x], [0 0 1 y -x 0].
        let g = nalgebra::Matrix3x6::new(
            1.0, 0.0, 0.0, 0.0, z, -y, //
            0.0, 1.0, 0.0, -z, 0.0, x, //
            0.0, 0.0, 1.0, y, -x, 0.0,
        );
        sigma += g.transpose() * g;
    }
    sigma
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Vector3, Vector6};

    #[test]
    fn overlap_of_shifted_grid() {
        // A 10 x 10 grid, 5 cm pitch; the source is the same grid shifted by
        // half its width: 50 of its 100 points land on target points.
        let grid: Vec<[f32; 3]> = (0..100)
            .map(|i| [(i % 10) as f32 * 0.05, (i / 10) as f32 * 0.05, 0.0])
            .collect();
        let tree = KdTree3::new(&grid).unwrap();
        let mut t = Transform::identity();
        t[(0, 3)] = 0.25;
        assert!((overlap_ratio(&tree, &grid, &t, OVERLAP_RADIUS_M) - 0.5).abs() < 1e-12);
        assert_eq!(
            overlap_ratio(&tree, &grid, &Transform::identity(), OVERLAP_RADIUS_M),
            1.0
        );
        t[(0, 3)] = 5.0;
        assert_eq!(overlap_ratio(&tree, &grid, &t, OVERLAP_RADIUS_M), 0.0);
    }

    #[test]
    fn info_gives_mean_squared_displacement() {
        let pts: Vec<[f32; 3]> = (0..50)
            .map(|i| {
                let f = i as f32;
                [
                    (f * 0.37).sin(),
                    (f * 0.71).cos() * 2.0,
                    1.0 + (f * 0.13).sin(),
                ]
            })
            .collect();
        let sigma = info_matrix(&pts);
        assert_eq!(sigma[(0, 0)], 50.0);
        assert!((sigma - sigma.transpose()).norm() < 1e-9);
        let t = Vector3::new(0.01, -0.02, 0.005);
        let w = Vector3::new(0.003, 0.001, -0.002);
        let e = Vector6::new(t.x, t.y, t.z, w.x, w.y, w.z);
        let quad = (e.transpose() * sigma * e)[(0, 0)] / sigma[(0, 0)];
        let rot = Rotation3::new(w);
        let mean: f64 = pts
            .iter()
            .map(|p| {
                let p = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                (rot * p + t - p).norm_squared()
            })
            .sum::<f64>()
            / 50.0;
        assert!((quad - mean).abs() < 1e-2 * mean, "{quad} vs {mean}");
    }
}
