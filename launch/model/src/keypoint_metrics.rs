//! What `eval` and the trainer's validation measure of the learned path besides the pose:
//! the patch inlier ratio of the superpoint matches (PIR) and the keypoint repeatability
//! curve of the dense saliency (KR, the paper's Table 4), with seeded random keypoints as
//! the peer (docs/method.md §12).

use d3former_common::metrics::{keypoint_repeatability, patch_inlier_ratio, patch_overlap};
use d3former_common::Transform;
use d3former_rkdl::{Patches, RkdlOutput};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Keypoint counts of the repeatability curve.
pub const KR_COUNTS: [usize; 8] = [4, 8, 16, 32, 64, 128, 256, 512];

/// Radii of the two metrics: patch overlap = the matching radius of the losses
/// (0.05 m / 0.6 m), KR = 0.1 m / 0.5 m (docs/method.md §11-12).
#[derive(Clone, Copy, Debug)]
pub struct KeypointRadii {
    pub patch_overlap_m: f64,
    pub repeatability_m: f64,
}

impl KeypointRadii {
    pub fn for_kitti(kitti: bool) -> Self {
        if kitti {
            Self {
                patch_overlap_m: 0.6,
                repeatability_m: 0.5,
            }
        } else {
            Self {
                patch_overlap_m: 0.05,
                repeatability_m: 0.1,
            }
        }
    }
}

/// PIR and the two KR curves (one value per [`KR_COUNTS`] entry) of one pair.
#[derive(Clone, Debug, serde::Serialize)]
pub struct KeypointRecord {
    pub pir: f64,
    pub superpoint_matches: usize,
    pub kr_saliency: Vec<f64>,
    pub kr_random: Vec<f64>,
}

/// The `n` points of highest score (ties: lower index first).
pub fn top_by_score(points: &[[f32; 3]], scores: &[f32], n: usize) -> Vec<[f32; 3]> {
    let mut order: Vec<usize> = (0..points.len().min(scores.len())).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
    order.into_iter().take(n).map(|i| points[i]).collect()
}

/// `n` points drawn without replacement by a ChaCha8 stream of `seed`.
pub fn random_points(points: &[[f32; 3]], n: usize, seed: u64) -> Vec<[f32; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.shuffle(&mut rng);
    order.into_iter().take(n).map(|i| points[i]).collect()
}

/// PIR of RKDL's superpoint matches, on the patches RKDL itself built.
///
/// # Shapes
/// `src_dense`: `[n_d, 3]` / `tgt_dense`: `[m_d, 3]`, the points `out`'s patches index.
pub fn superpoint_pir(
    out: &RkdlOutput,
    src_dense: &[[f32; 3]],
    tgt_dense: &[[f32; 3]],
    t_target_source: &Transform,
    radius_m: f64,
) -> f64 {
    let patch = |p: &Patches, dense: &[[f32; 3]], node: u32| -> Vec<[f32; 3]> {
        let (idx, mask) = p.row(node as usize);
        idx.iter()
            .zip(mask)
            .filter(|(_, &m)| m)
            .map(|(&i, _)| dense[i as usize])
            .collect()
    };
    let overlaps: Vec<f64> = out
        .superpoint_matches
        .iter()
        .map(|m| {
            let (ps, pt) = (
                patch(&out.src_patches, src_dense, m.src),
                patch(&out.tgt_patches, tgt_dense, m.tgt),
            );
            patch_overlap(&ps, &pt, t_target_source, radius_m)
        })
        .collect();
    patch_inlier_ratio(&overlaps)
}

/// KR of the top-N salient dense points, and of N random dense points (seeded per pair).
pub fn repeatability_curves(
    out: &RkdlOutput,
    src_dense: &[[f32; 3]],
    tgt_dense: &[[f32; 3]],
    t_target_source: &Transform,
    radius_m: f64,
    seed: u64,
) -> (Vec<f64>, Vec<f64>) {
    let (s, t) = (src_dense, tgt_dense);
    let salient = KR_COUNTS
        .iter()
        .map(|&n| {
            let (ks, kt) = (
                top_by_score(s, &out.src_dense_saliency, n),
                top_by_score(t, &out.tgt_dense_saliency, n),
            );
            keypoint_repeatability(&ks, &kt, t_target_source, radius_m)
        })
        .collect();
    let random = KR_COUNTS
        .iter()
        .map(|&n| {
            let (ks, kt) = (
                random_points(s, n, seed),
                random_points(t, n, seed ^ 0x9e37_79b9_7f4a_7c15),
            );
            keypoint_repeatability(&ks, &kt, t_target_source, radius_m)
        })
        .collect();
    (salient, random)
}

/// Mean of each column over the pairs that have a record.
pub fn mean_curve(rows: &[&Vec<f64>]) -> Vec<f64> {
    (0..KR_COUNTS.len())
        .map(|i| rows.iter().map(|r| r[i]).sum::<f64>() / rows.len().max(1) as f64)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn top_by_score_takes_the_highest_and_breaks_ties_by_index() {
        let pts = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [3.0, 0.0, 0.0],
        ];
        let top = top_by_score(&pts, &[0.1, 0.9, 0.5, 0.9], 3);
        assert_eq!(top, vec![[1.0, 0.0, 0.0], [3.0, 0.0, 0.0], [2.0, 0.0, 0.0]]);
        assert_eq!(top_by_score(&pts, &[0.0; 4], 10).len(), 4);
    }

    #[test]
    fn random_points_are_distinct_and_seeded() {
        let pts: Vec<[f32; 3]> = (0..50).map(|i| [i as f32, 0.0, 0.0]).collect();
        let a = random_points(&pts, 20, 3);
        assert_eq!(a, random_points(&pts, 20, 3));
        assert_ne!(a, random_points(&pts, 20, 4));
        let mut xs: Vec<i32> = a.iter().map(|p| p[0] as i32).collect();
        xs.sort();
        xs.dedup();
        assert_eq!(xs.len(), 20);
    }

    #[test]
    fn mean_curve_averages_columns() {
        let (a, b) = (vec![1.0; 8], vec![0.0; 8]);
        assert_eq!(mean_curve(&[&a, &b]), vec![0.5; 8]);
    }
}
