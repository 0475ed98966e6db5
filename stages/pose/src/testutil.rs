//! Test helpers: random poses, point sets and synthetic correspondences.

use d3former_common::cloud::transform_point;
use d3former_common::metrics::{rre_deg, rte_m};
use d3former_common::{Correspondences, Transform};
use nalgebra::{Rotation3, Unit, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::svd::to_transform;

pub fn random_pose(seed: u64, translation_m: f64) -> Transform {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let axis = Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    ) + Vector3::new(1e-3, 0.0, 0.0);
    let angle = rng.random_range(0.1..3.0);
    let r = Rotation3::from_axis_angle(&Unit::new_normalize(axis), angle);
    let t = Vector3::new(
        rng.random_range(-translation_m..translation_m),
        rng.random_range(-translation_m..translation_m),
        rng.random_range(-translation_m..translation_m),
    );
    to_transform(r.matrix(), &t)
}

pub fn random_points(seed: u64, n: usize, half_extent_m: f32) -> Vec<[f32; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let h = half_extent_m;
    (0..n)
        .map(|_| {
            [
                rng.random_range(-h..h),
                rng.random_range(-h..h),
                rng.random_range(-h..h),
            ]
        })
        .collect()
}

/// `n` correspondences of which `inlier_ratio` follow `t_gt` (plus uniform noise of
/// `noise_m` per axis) and the rest pair random points; `patch` = index / `patch_size`.
pub fn synthetic(
    seed: u64,
    t_gt: &Transform,
    n: usize,
    inlier_ratio: f64,
    noise_m: f32,
) -> Correspondences {
    synthetic_scaled(seed, t_gt, n, inlier_ratio, noise_m, 1.5)
}

/// [`synthetic`] in a cube of half extent `half_extent_m`.
pub fn synthetic_scaled(
    seed: u64,
    t_gt: &Transform,
    n: usize,
    inlier_ratio: f64,
    noise_m: f32,
    half_extent_m: f32,
) -> Correspondences {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let src = random_points(seed ^ 0x5eed, n, half_extent_m);
    let mut c = Correspondences::default();
    for (i, p) in src.iter().enumerate() {
        let inlier = rng.random_bool(inlier_ratio);
        let q = if inlier {
            let q = transform_point(t_gt, p);
            [
                q[0] + rng.random_range(-noise_m..=noise_m),
                q[1] + rng.random_range(-noise_m..=noise_m),
                q[2] + rng.random_range(-noise_m..=noise_m),
            ]
        } else {
            let q = random_points(rng.random(), 1, half_extent_m)[0];
            transform_point(t_gt, &q)
        };
        c.push(*p, q, rng.random_range(0.2..1.0), i as u32);
    }
    c
}

/// RRE (degrees) and RTE (metres) of `t_est` against `t_gt`, as the benchmarks measure them.
pub fn pose_errors(t_est: &Transform, t_gt: &Transform) -> (f64, f64) {
    (rre_deg(t_est, t_gt), rte_m(t_est, t_gt))
}
