use super::*;
use crate::testutil::{pose_errors, random_pose, synthetic, synthetic_scaled};
use d3former_common::metrics::rre_deg;

#[test]
fn ransac_50k_recovers_pose_with_70_percent_outliers() {
    let t_gt = random_pose(3, 1.0);
    let corr = synthetic(11, &t_gt, 5000, 0.3, 0.01);
    let ransac = Ransac::new(RansacConfig::indoor()).unwrap();
    let res = ransac.forward(&corr).unwrap();
    let (rre, rte) = pose_errors(&res.t_target_source, &t_gt);
    assert!(rre < 1.0, "rre {rre}");
    assert!(rte < 0.05, "rte {rte}");
    // About 30% of 5000 are inliers (noise 1 cm per axis < 5 cm threshold).
    assert!(
        (1350..=1650).contains(&res.num_inliers),
        "{}",
        res.num_inliers
    );
    assert!(res.inlier_rmse_m < 0.02);
    assert!(res.num_hypotheses_scored > 0 && res.num_hypotheses_scored < 50_000);
}

#[test]
fn same_seed_same_result_on_1_and_2_threads() {
    let t_gt = random_pose(5, 1.0);
    let corr = synthetic(12, &t_gt, 2000, 0.2, 0.01);
    let cfg = RansacConfig {
        iterations: 5000,
        seed: 42,
        ..RansacConfig::indoor()
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| Ransac::new(cfg.clone()).unwrap().forward(&corr).unwrap())
    };
    let a = run(1);
    let b = run(2);
    assert_eq!(a, b);
    assert_eq!(a, run(2));
    // A different seed draws different samples (the result may still coincide).
    let other = RansacConfig {
        seed: 43,
        ..cfg.clone()
    };
    let c = Ransac::new(other).unwrap().forward(&corr).unwrap();
    assert!(rre_deg(&c.t_target_source, &t_gt) < 2.0);
}

#[test]
fn edge_check_rejects_inconsistent_samples() {
    let s = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    let ok = [[5.0, 0.0, 0.0], [5.0, 1.0, 0.0], [4.0, 0.0, 0.0]];
    let bad = [[5.0, 0.0, 0.0], [5.0, 1.5, 0.0], [4.0, 0.0, 0.0]];
    assert!(edges_consistent(&s, &ok, 0.9));
    assert!(!edges_consistent(&s, &bad, 0.9));
    assert!(edges_consistent(&s, &bad, 0.0));
}

#[test]
fn errors_instead_of_nan() {
    let ransac = Ransac::new(RansacConfig {
        iterations: 100,
        ..RansacConfig::indoor()
    })
    .unwrap();
    let mut corr = Correspondences::default();
    corr.push([0.0; 3], [0.0; 3], 1.0, 0);
    corr.push([1.0, 0.0, 0.0], [1.0, 0.0, 0.0], 1.0, 0);
    assert!(matches!(
        ransac.forward(&corr),
        Err(PoseError::TooFewPoints {
            needed: 3,
            got: 2,
            ..
        })
    ));
    // Collinear points: every sample is degenerate.
    let mut line = Correspondences::default();
    for i in 0..20 {
        let p = [i as f32 * 0.1, i as f32 * 0.2, 0.0];
        line.push(p, p, 1.0, 0);
    }
    assert!(matches!(
        ransac.forward(&line),
        Err(PoseError::NoValidHypothesis { .. })
    ));
    let mut nan = line.clone();
    nan.tgt[3][0] = f32::NAN;
    assert!(matches!(
        ransac.forward(&nan),
        Err(PoseError::NonFinitePoint {
            what: "tgt",
            index: 3
        })
    ));
    assert!(Ransac::new(RansacConfig {
        sample_size: 2,
        ..RansacConfig::indoor()
    })
    .is_err());
}

#[test]
fn outdoor_preset_recovers_lidar_scale_pose_with_80_percent_outliers() {
    let t_gt = random_pose(9, 5.0);
    // +-30 m scene, 5 cm noise per axis, 0.3 m threshold, 4-point samples.
    let corr = synthetic_scaled(13, &t_gt, 3000, 0.2, 0.05, 30.0);
    let ransac = Ransac::new(RansacConfig::outdoor()).unwrap();
    let res = ransac.forward(&corr).unwrap();
    let (rre, rte) = pose_errors(&res.t_target_source, &t_gt);
    assert!(rre < 0.5 && rte < 0.3, "rre {rre} rte {rte}");
    assert!(
        (520..=680).contains(&res.num_inliers),
        "{}",
        res.num_inliers
    );
}
