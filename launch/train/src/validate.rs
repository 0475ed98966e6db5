//! Periodic validation on the val split: FMR, IR and RR of the inference path
//! (fused backbone, tabulated FEDL, RKDL matching, LGR), as GeoTransformer's
//! training-time evaluator: IR at 0.1 m (1.0 m KITTI), FMR at IR >= 0.05, a pair
//! registered when the RMSE of the source points under `T_gt^-1 T_est` is < 0.2 m
//! (KITTI: RRE < 5 deg and RTE < 2 m).

use anyhow::Result;
use d3former_common::metrics::{
    feature_match_recall, inlier_ratio, kitti_registered, FMR_INLIER_RATIO,
};
use d3former_common::{PointCloud, Transform};
use d3former_pose::{Estimator, EstimatorConfig};
use serde::Serialize;

use super::data::{load_sample, DataConfig, Layout, PairSet};
use d3former_model::Model;
use d3former_model::{superpoint_pir, KeypointRadii};

/// Validation metrics over the evaluated pairs.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct ValMetrics {
    pub pairs: usize,
    pub inlier_ratio: f64,
    pub feature_match_recall: f64,
    pub registration_recall: f64,
    /// Share of superpoint matches whose patches overlap under GT (docs/method.md §12): the first
    /// metric to show a feature collapse (FMR stays 0 long before and after).
    pub patch_inlier_ratio: f64,
}

fn rmse_under(t_gt: &Transform, t_est: &Transform, pts: &[[f32; 3]]) -> f64 {
    let Some(inv) = t_gt.try_inverse() else {
        return f64::INFINITY;
    };
    let d = inv * t_est;
    let sum: f64 = pts
        .iter()
        .map(|p| {
            let q = d3former_common::cloud::transform_point(&d, p);
            (0..3)
                .map(|c| (q[c] - p[c]) as f64)
                .map(|x| x * x)
                .sum::<f64>()
        })
        .sum();
    (sum / pts.len().max(1) as f64).sqrt()
}

/// The turn of validation pair `i`'s source, seeded by `seed` and `i`: uniform over SO(3)
/// (the RotatedMatch protocol), or, where the recipe turns its training pairs LiDAR-like
/// (`data.tilt_max_deg`), a uniform yaw with a tilt up to that bound, as `d3former eval
/// --rotate-tilt-max` turns them.
fn val_turn(data: &DataConfig, seed: u64, i: usize) -> nalgebra::UnitQuaternion<f64> {
    use d3former_common::geometry::{uniform_rotation, yaw_tilt_rotation};
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(super::data::mix_seed(&[
        seed,
        0x0007_07a7,
        i as u64,
    ]));
    match data.tilt_max_deg {
        None => uniform_rotation(&mut rng),
        Some(t) => yaw_tilt_rotation(&mut rng, 180.0, t),
    }
}

/// Runs the inference path on the first `max_pairs` pairs of `set` (no
/// augmentation; with `rotated`, each source turned about its centroid by
/// [`val_turn`]) and scores them.
pub fn validate(
    model: &Model,
    set: &PairSet,
    data: &DataConfig,
    max_pairs: usize,
    seed: u64,
    rotated: bool,
) -> Result<ValMetrics> {
    let outdoor = data.layout == Layout::Kitti;
    let (ir_radius, est_cfg) = if outdoor {
        (1.0, EstimatorConfig::outdoor())
    } else {
        (0.1, EstimatorConfig::indoor())
    };
    let mut irs = Vec::new();
    let mut pirs = Vec::new();
    let overlap_radius_m = KeypointRadii::for_kitti(outdoor).patch_overlap_m;
    let mut registered = 0usize;
    for (i, pair) in set.pairs.iter().take(max_pairs).enumerate() {
        let mut s = load_sample(pair, data, seed, (0, i as u64, 0), false)?;
        if rotated {
            use d3former_common::geometry::{centroid, transform_points, turn_about};
            let m = turn_about(&val_turn(data, seed, i), &centroid(&s.source));
            transform_points(&m, &mut s.source);
            s.t_target_source *= m.try_inverse().unwrap_or_else(Transform::identity);
        }
        // The inference path itself, as `register` runs it (budget, segmentation by the
        // model's own backbone, LGR), on the pair's points as loaded.
        let (target, source) = (
            model.prepare(&PointCloud::new(s.target.clone()), None)?,
            model.prepare(&PointCloud::new(s.source.clone()), None)?,
        );
        let out = model.infer(&source, &target, model.cfg.rkdl.samples)?;
        irs.push(inlier_ratio(
            &out.correspondences,
            &s.t_target_source,
            ir_radius,
        ));
        pirs.push(superpoint_pir(
            &out,
            &source.backbone.dense_points,
            &target.backbone.dense_points,
            &s.t_target_source,
            overlap_radius_m,
        ));
        if let Ok(res) = Estimator::Lgr.estimate(&out.correspondences, &est_cfg) {
            let ok = if outdoor {
                kitti_registered(&res.t_target_source, &s.t_target_source)
            } else {
                rmse_under(&s.t_target_source, &res.t_target_source, &s.source) < 0.2
            };
            registered += ok as usize;
        }
    }
    let n = irs.len();
    Ok(ValMetrics {
        pairs: n,
        inlier_ratio: irs.iter().sum::<f64>() / n.max(1) as f64,
        feature_match_recall: feature_match_recall(&irs, FMR_INLIER_RATIO),
        registration_recall: registered as f64 / n.max(1) as f64,
        patch_inlier_ratio: pirs.iter().sum::<f64>() / n.max(1) as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    /// Without a tilt bound the validation turns are uniform over SO(3) (large tilts
    /// occur); with one they stay within it (z moves by at most the bound) while the yaw
    /// still covers the circle; the same seed and pair give the same turn.
    #[test]
    fn validation_turns_follow_the_recipes_tilt_bound() {
        let mut data = crate::TrainConfig::defaults(Layout::Kitti).unwrap().data;
        let tilt_deg = |q: &nalgebra::UnitQuaternion<f64>| {
            (q * Vector3::z())
                .dot(&Vector3::z())
                .clamp(-1.0, 1.0)
                .acos()
                .to_degrees()
        };
        data.tilt_max_deg = None;
        let free: Vec<f64> = (0..64).map(|i| tilt_deg(&val_turn(&data, 7, i))).collect();
        assert!(
            free.iter().any(|&t| t > 60.0),
            "uniform turns tilt far: {free:?}"
        );
        data.tilt_max_deg = Some(5.0);
        let turns: Vec<_> = (0..64).map(|i| val_turn(&data, 7, i)).collect();
        assert!(turns.iter().all(|q| tilt_deg(q) <= 5.0 + 1e-9));
        let yaws: Vec<f64> = turns
            .iter()
            .map(|q| {
                let x = q * Vector3::x();
                x.y.atan2(x.x).to_degrees()
            })
            .collect();
        assert!(yaws.iter().any(|&y| y > 90.0) && yaws.iter().any(|&y| y < -90.0));
        assert_eq!(val_turn(&data, 7, 3), val_turn(&data, 7, 3));
    }
}
