//! Inlier ratio and feature match recall.

use crate::cloud::{to_vec3, transform_point};
use crate::{Correspondences, Transform};

/// FMR counts a pair as matched when its IR reaches this (0.05).
pub const FMR_INLIER_RATIO: f64 = 0.05;

/// IR: fraction of correspondences with `|tgt - T_gt src| < threshold_m`
/// (0.1 m on 3DMatch, 1.0 m on KITTI). 0 for no correspondences.
///
/// # Shapes
/// `corr.src`, `corr.tgt`: `[n, 3]` (pairs beyond the shorter column are ignored).
pub fn inlier_ratio(corr: &Correspondences, t_gt: &Transform, threshold_m: f64) -> f64 {
    let n = corr.src.len().min(corr.tgt.len());
    if n == 0 {
        return 0.0;
    }
    let inliers = corr
        .src
        .iter()
        .zip(&corr.tgt)
        .filter(|(s, t)| {
            let d = to_vec3(&transform_point(t_gt, s)) - to_vec3(t);
            d.norm() < threshold_m
        })
        .count();
    inliers as f64 / n as f64
}

/// FMR: fraction of pairs whose inlier ratio is at least `min_inlier_ratio`
/// ([`FMR_INLIER_RATIO`] = 0.05). 0 for no pairs.
pub fn feature_match_recall(inlier_ratios: &[f64], min_inlier_ratio: f64) -> f64 {
    if inlier_ratios.is_empty() {
        return 0.0;
    }
    let ok = inlier_ratios
        .iter()
        .filter(|&&ir| ir >= min_inlier_ratio)
        .count();
    ok as f64 / inlier_ratios.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ir_counts_correspondences_within_threshold() {
        let mut t_gt = Transform::identity();
        t_gt[(0, 3)] = 1.0; // src x + 1 = tgt
        let mut c = Correspondences::default();
        c.push([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 1.0, 0); // exact
        c.push([0.0, 0.0, 0.0], [1.09, 0.0, 0.0], 1.0, 0); // 0.09
        c.push([0.0, 0.0, 0.0], [1.0, 0.11, 0.0], 1.0, 0); // 0.11
        c.push([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 1.0, 0); // 1.0
        assert!((inlier_ratio(&c, &t_gt, 0.1) - 0.5).abs() < 1e-12);
        assert!((inlier_ratio(&c, &t_gt, 1.01) - 1.0).abs() < 1e-12);
        assert_eq!(inlier_ratio(&Correspondences::default(), &t_gt, 0.1), 0.0);
    }

    #[test]
    fn fmr_is_share_of_pairs_at_or_above_five_percent() {
        let irs = [0.0, 0.049, 0.05, 0.5];
        assert!((feature_match_recall(&irs, FMR_INLIER_RATIO) - 0.5).abs() < 1e-12);
        assert_eq!(feature_match_recall(&[], FMR_INLIER_RATIO), 0.0);
    }
}
