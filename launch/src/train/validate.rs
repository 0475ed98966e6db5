//! Periodic validation on the val split: FMR, IR and RR of the inference path
//! (fused backbone, tabulated FEDL, RKDL matching, LGR), as GeoTransformer's
//! training-time evaluator: IR at 0.1 m (1.0 m KITTI), FMR at IR >= 0.05, a pair
//! registered when the RMSE of the source points under `T_gt^-1 T_est` is < 0.2 m
//! (KITTI: RRE < 5 deg and RTE < 2 m).

use anyhow::Result;
use d3former_common::metrics::{
    feature_match_recall, inlier_ratio, kitti_registered, FMR_INLIER_RATIO,
};
use d3former_common::Transform;
use d3former_fedl::{salient_masks, FedlInput};
use d3former_pose::{Estimator, EstimatorConfig};
use d3former_rkdl::RkdlCloud;
use serde::Serialize;

use super::data::{load_sample, DataConfig, Layout, PairSet};
use super::forward::{prepare_cloud, Segmenter};
use crate::keypoint_metrics::{superpoint_pir, KeypointRadii};
use crate::model::Model;

/// Validation metrics over the evaluated pairs.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct ValMetrics {
    pub pairs: usize,
    pub inlier_ratio: f64,
    pub feature_match_recall: f64,
    pub registration_recall: f64,
    /// Share of superpoint matches whose patches overlap under GT (DESIGN §12): the first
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

/// Runs the inference path on the first `max_pairs` pairs of `set` (no
/// augmentation; with `rotated`, each source turned about its centroid by a uniform
/// rotation seeded by `seed` and the pair's index: the RotatedMatch protocol) and scores
/// them.
pub fn validate(
    model: &Model,
    seg: Segmenter<'_>,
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
            use d3former_common::geometry::{
                centroid, transform_points, turn_about, uniform_rotation,
            };
            use rand::SeedableRng;
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(super::data::mix_seed(&[
                seed,
                0x0007_07a7,
                i as u64,
            ]));
            let m = turn_about(&uniform_rotation(&mut rng), &centroid(&s.source));
            transform_points(&m, &mut s.source);
            s.t_target_source *= m.try_inverse().unwrap_or_else(Transform::identity);
        }
        let pt = prepare_cloud(&s.target, &model.cfg, model.cfg.subsample_seed)?;
        let ps = prepare_cloud(&s.source, &model.cfg, model.cfg.subsample_seed)?;
        let bt = model.backbone.forward_inference(&pt.tensors)?;
        let bs = model.backbone.forward_inference(&ps.tensors)?;
        let (sal_t, sal_s) = match seg {
            Segmenter::Off => (
                vec![false; bt.superpoints.len()],
                vec![false; bs.superpoints.len()],
            ),
            Segmenter::Frozen(bb) => {
                let (ft, fs) = (
                    bb.forward_inference(&pt.tensors)?,
                    bb.forward_inference(&ps.tensors)?,
                );
                let m = salient_masks(
                    &fs.superpoint_feats,
                    &fs.superpoint_neighbors,
                    &ft.superpoint_feats,
                    &ft.superpoint_neighbors,
                    model.cfg.fedl.salient_fraction,
                )?;
                (m.tgt_salient, m.src_salient)
            }
            Segmenter::Own => {
                let m = salient_masks(
                    &bs.superpoint_feats,
                    &bs.superpoint_neighbors,
                    &bt.superpoint_feats,
                    &bt.superpoint_neighbors,
                    model.cfg.fedl.salient_fraction,
                )?;
                (m.tgt_salient, m.src_salient)
            }
        };
        let (f_s, f_t) = model.fedl.forward(
            FedlInput {
                points: &bs.superpoints,
                feats: &bs.superpoint_feats,
                salient: &sal_s,
            },
            FedlInput {
                points: &bt.superpoints,
                feats: &bt.superpoint_feats,
                salient: &sal_t,
            },
        )?;
        let dl = bt.dense_level;
        let out = model.rkdl.forward(
            RkdlCloud {
                superpoints: &bs.superpoints,
                superpoint_feats: &f_s,
                dense_points: &bs.dense_points,
                dense_feats: &bs.dense_feats,
                dense_neighbors: &ps.pyramid.levels[dl].neighbors,
            },
            RkdlCloud {
                superpoints: &bt.superpoints,
                superpoint_feats: &f_t,
                dense_points: &bt.dense_points,
                dense_feats: &bt.dense_feats,
                dense_neighbors: &pt.pyramid.levels[dl].neighbors,
            },
            model.cfg.rkdl.samples,
        )?;
        irs.push(inlier_ratio(
            &out.correspondences,
            &s.t_target_source,
            ir_radius,
        ));
        pirs.push(superpoint_pir(
            &out,
            &bs.dense_points,
            &bt.dense_points,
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
