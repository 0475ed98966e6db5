use super::*;
use crate::testutil::{pose_errors, random_points, random_pose};
use d3former_common::cloud::transform_point;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `patches` patches of `per_patch` correspondences; a share `inlier_patches` follows
/// `t_gt` (1 cm noise), every other patch follows its own random pose.
fn patchy(
    seed: u64,
    t_gt: &Transform,
    patches: u32,
    per_patch: usize,
    inlier_patches: f64,
) -> Correspondences {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut c = Correspondences::default();
    for p in 0..patches {
        let centre = random_points(rng.random(), 1, 1.5)[0];
        let pose = if rng.random_bool(inlier_patches) {
            *t_gt
        } else {
            random_pose(rng.random(), 1.0)
        };
        for q in random_points(rng.random(), per_patch, 0.1) {
            let s = [centre[0] + q[0], centre[1] + q[1], centre[2] + q[2]];
            let mut t = transform_point(&pose, &s);
            for x in &mut t {
                *x += rng.random_range(-0.01..0.01);
            }
            c.push(s, t, rng.random_range(0.3..1.0), p);
        }
    }
    c
}

use d3former_common::Transform;

#[test]
fn recovers_pose_when_most_patches_are_outliers() {
    let t_gt = random_pose(21, 1.0);
    let corr = patchy(1, &t_gt, 256, 20, 0.2);
    let res = Lgr::new(LgrConfig::indoor())
        .unwrap()
        .forward(&corr)
        .unwrap();
    let (rre, rte) = pose_errors(&res.t_target_source, &t_gt);
    assert!(rre < 1.0 && rte < 0.05, "rre {rre} rte {rte}");
    assert_eq!(res.num_hypotheses, 256);
    assert_eq!(res.num_hypotheses_scored, 256);
    assert_eq!(res.refine_iters, 5);
    // ~20% of 5120 correspondences are inliers; outlier patches may add a few.
    assert!(
        res.num_inliers > 700 && res.num_inliers < 1500,
        "{}",
        res.num_inliers
    );
}

#[test]
fn without_patches_starts_from_global_svd() {
    let t_gt = random_pose(22, 1.0);
    let src = random_points(3, 30, 1.0);
    let mut corr = Correspondences::default();
    for (i, s) in src.iter().enumerate() {
        // Every correspondence its own patch: no patch has 3.
        corr.push(*s, transform_point(&t_gt, s), 1.0, i as u32);
    }
    let res = Lgr::new(LgrConfig::indoor())
        .unwrap()
        .forward(&corr)
        .unwrap();
    assert_eq!(res.num_hypotheses_scored, 0);
    assert!((res.t_target_source - t_gt).abs().max() < 1e-6);
    assert_eq!(res.num_inliers, 30);
}

#[test]
fn deterministic_across_thread_counts() {
    let t_gt = random_pose(23, 1.0);
    let corr = patchy(2, &t_gt, 64, 10, 0.3);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            Lgr::new(LgrConfig::indoor())
                .unwrap()
                .forward(&corr)
                .unwrap()
        })
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn degenerate_inputs_are_errors() {
    let lgr = Lgr::new(LgrConfig::indoor()).unwrap();
    let mut corr = Correspondences::default();
    for i in 0..5 {
        let p = [i as f32, 0.0, 0.0];
        corr.push(p, p, 1.0, 0);
    }
    assert!(matches!(
        lgr.forward(&corr),
        Err(PoseError::Degenerate { .. })
    ));
    let mut zero = patchy(3, &Transform::identity(), 4, 5, 1.0);
    zero.weights.iter_mut().for_each(|w| *w = 0.0);
    assert!(matches!(
        lgr.forward(&zero),
        Err(PoseError::ZeroWeights { .. })
    ));
    let mut short = zero.clone();
    short.patch.pop();
    assert!(matches!(
        lgr.forward(&short),
        Err(PoseError::LengthMismatch { .. })
    ));
    assert!(Lgr::new(LgrConfig {
        min_patch_correspondences: 2,
        ..LgrConfig::indoor()
    })
    .is_err());
}
