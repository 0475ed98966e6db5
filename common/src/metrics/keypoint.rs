//! Keypoint repeatability (KR) and patch inlier ratio (PIR).
//!
//! Both use exhaustive nearest-neighbour search: `O(n m)`, meant for the sizes these
//! metrics see (top-N keypoints with N <= 512, superpoint patches of tens of points).

use crate::cloud::transform_point;
use crate::Transform;

fn dist2(a: &[f32; 3], b: &[f32; 3]) -> f64 {
    (0..3).map(|k| (a[k] as f64 - b[k] as f64).powi(2)).sum()
}

/// Share of `src` points that, mapped by `t_gt`, have a `tgt` point within `radius_m`.
fn share_within(src: &[[f32; 3]], tgt: &[[f32; 3]], t_gt: &Transform, radius_m: f64) -> f64 {
    if src.is_empty() {
        return 0.0;
    }
    let r2 = radius_m * radius_m;
    let hits = src
        .iter()
        .filter(|s| {
            let p = transform_point(t_gt, s);
            tgt.iter().any(|q| dist2(&p, q) < r2)
        })
        .count();
    hits as f64 / src.len() as f64
}

/// KR: share of the source's top-N keypoints whose nearest target keypoint, under `t_gt`,
/// lies within `radius_m` (0.1 m 3DMatch, 0.5 m KITTI). 0 when `src_keypoints` is empty.
///
/// # Shapes
/// `src_keypoints`: `[N, 3]` and `tgt_keypoints`: `[M, 3]`, each already the top-N by score.
pub fn keypoint_repeatability(
    src_keypoints: &[[f32; 3]],
    tgt_keypoints: &[[f32; 3]],
    t_gt: &Transform,
    radius_m: f64,
) -> f64 {
    share_within(src_keypoints, tgt_keypoints, t_gt, radius_m)
}

/// Overlap of one superpoint match: share of the source patch's points with a target patch
/// point within `radius_m` under `t_gt` (0.05 m 3DMatch, 0.6 m KITTI).
///
/// # Shapes
/// `src_patch`: `[k, 3]`, `tgt_patch`: `[l, 3]`.
pub fn patch_overlap(
    src_patch: &[[f32; 3]],
    tgt_patch: &[[f32; 3]],
    t_gt: &Transform,
    radius_m: f64,
) -> f64 {
    share_within(src_patch, tgt_patch, t_gt, radius_m)
}

/// PIR: share of superpoint matches whose patches overlap under GT (`overlap > 0`), given
/// one overlap value per match (e.g. from [`patch_overlap`]). 0 for no matches.
pub fn patch_inlier_ratio(overlaps: &[f64]) -> f64 {
    if overlaps.is_empty() {
        return 0.0;
    }
    overlaps.iter().filter(|&&o| o > 0.0).count() as f64 / overlaps.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn kr_counts_keypoints_with_a_close_partner() {
        let t_gt = Transform::new_translation(&Vector3::new(0.0, 0.0, 1.0)); // src z + 1 = tgt
        let src = [0.0, 1.0, 2.0, 3.0].map(|x| [x, 0.0, 0.0]);
        let tgt = [
            [0.05, 0.0, 1.0],
            [1.0, 0.15, 1.0],
            [2.0, 0.0, 1.09],
            [9.0, 9.0, 9.0],
        ];
        // Keypoints 0 (0.05) and 2 (0.09) are within 0.1 m; 1 (0.15) and 3 are not.
        assert!((keypoint_repeatability(&src, &tgt, &t_gt, 0.1) - 0.5).abs() < 1e-12);
        assert!((keypoint_repeatability(&src, &tgt, &t_gt, 0.2) - 0.75).abs() < 1e-12);
        assert_eq!(keypoint_repeatability(&[], &tgt, &t_gt, 0.1), 0.0);
        assert_eq!(keypoint_repeatability(&src, &[], &t_gt, 0.1), 0.0);
    }

    #[test]
    fn pir_from_patch_overlaps() {
        let id = Transform::identity();
        let a = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]];
        let b = [[0.12, 0.0, 0.0]];
        let far = [[5.0, 0.0, 0.0]];
        assert!((patch_overlap(&a, &b, &id, 0.05) - 0.5).abs() < 1e-12);
        assert_eq!(patch_overlap(&a, &far, &id, 0.05), 0.0);
        let overlaps = [
            patch_overlap(&a, &b, &id, 0.05),
            patch_overlap(&a, &far, &id, 0.05),
            1.0,
        ];
        assert!((patch_inlier_ratio(&overlaps) - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(patch_inlier_ratio(&[]), 0.0);
    }
}
