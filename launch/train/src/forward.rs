//! The losses of one training pair around the model's training forward
//! ([`Model::forward_coarse`], then [`Model::forward_fine`] on at most 128 GT superpoint
//! pairs): the circle loss on FEDL's superpoint features and the fine NLL on RKDL's log
//! assignment.

use anyhow::Result;
use candle_core::{DType, Tensor};
use d3former_common::{profile, Transform};
use d3former_rkdl::Patches;
use serde::{Deserialize, Serialize};

use super::loss_circle::{circle_loss, CircleLossConfig};
use super::loss_fine::{fine_loss, FineLabels, PatchPoints};
use super::targets::{node_overlaps, patch_points, sample_fine_targets};
use d3former_model::Model;
pub use d3former_model::{PreparedCloud, Segmenter};

/// Loss numbers (docs/method.md §11; defaults: `configs/train/<family>.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossConfig {
    pub circle: CircleLossConfig,
    /// GT matching radius for patch overlaps and fine labels.
    pub matching_radius_m: f32,
    /// GT superpoint pairs for the fine stage: at most `fine_max_pairs`
    /// with overlap > `fine_min_overlap`.
    pub fine_max_pairs: usize,
    pub fine_min_overlap: f32,
    pub weight_coarse: f64,
    pub weight_fine: f64,
}

/// Losses of one step; `total` carries the graph.
pub struct StepLosses {
    pub total: Tensor,
    pub coarse: Option<f64>,
    pub fine: Option<f64>,
    /// GT superpoint pairs with overlap > 0, and those used by the fine stage.
    pub gt_pairs: usize,
    pub fine_pairs: usize,
    /// Superpoints of target and source.
    pub superpoints: [usize; 2],
    /// Wall time of the forward parts: `backbone`, `fedl`, `coarse`, `fine` (ms).
    pub forward_ms: Vec<(&'static str, f64)>,
    /// How spread FEDL's output features are (the collapse diagnostic).
    pub spread: FeatureSpread,
}

/// Distances between FEDL's L2-normalised superpoint features of one pair: the mean over
/// GT-overlapping pairs (positives), over all pairs, and the standard deviation over all
/// pairs. A collapse to equidistant features shows as `all_std -> 0` with
/// `positive_mean ~ all_mean` (all distances near sqrt(2)).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct FeatureSpread {
    pub positive_mean: f64,
    pub all_mean: f64,
    pub all_std: f64,
}

impl FeatureSpread {
    /// # Shapes
    /// `target_feats`: `[m, c]`, `source_feats`: `[n, c]`, unit rows.
    pub fn measure(
        target_feats: &Tensor,
        source_feats: &Tensor,
        overlaps: &[(u32, u32, f32)],
    ) -> Result<Self> {
        let d: Vec<Vec<f32>> =
            super::loss_circle::feature_distances(&target_feats.detach(), &source_feats.detach())?
                .to_vec2()?;
        let all: Vec<f64> = d.iter().flatten().map(|&x| x as f64).collect();
        let n = all.len().max(1) as f64;
        let all_mean = all.iter().sum::<f64>() / n;
        let all_std = (all.iter().map(|x| (x - all_mean).powi(2)).sum::<f64>() / n).sqrt();
        let pos: Vec<f64> = overlaps
            .iter()
            .filter_map(|&(i, j, _)| {
                d.get(i as usize)
                    .and_then(|r| r.get(j as usize))
                    .map(|&x| x as f64)
            })
            .collect();
        let positive_mean = if pos.is_empty() {
            f64::NAN
        } else {
            pos.iter().sum::<f64>() / pos.len() as f64
        };
        Ok(Self {
            positive_mean,
            all_mean,
            all_std,
        })
    }
}

fn scalar(t: &Option<Tensor>) -> Result<Option<f64>> {
    Ok(match t {
        Some(t) => Some(t.to_dtype(DType::F64)?.to_scalar::<f64>()?),
        None => None,
    })
}

/// The training forward of `model` on one pair; `None` when the pair gives no
/// loss (no GT superpoint overlap).
pub fn train_losses(
    model: &Model,
    seg: Segmenter<'_>,
    target: &PreparedCloud,
    source: &PreparedCloud,
    t_target_source: &Transform,
    cfg: &LossConfig,
    seed: u64,
) -> Result<Option<StepLosses>> {
    let coarse = model.forward_coarse(target, source, seg)?;
    let mut forward_ms = coarse.forward_ms.clone();
    let mut clock = std::time::Instant::now();
    let mut lap = |name: &'static str| {
        forward_ms.push((name, clock.elapsed().as_secs_f64() * 1e3));
        clock = std::time::Instant::now();
    };
    let (bt, bs) = (&coarse.target, &coarse.source);
    let (f_t, f_s) = (&coarse.target_feats, &coarse.source_feats);
    let (pt, ps) = (&coarse.target_patches, &coarse.source_patches);
    let k = model.cfg.rkdl.num_points_in_patch;
    let r = cfg.matching_radius_m;
    let span = profile::span("loss_coarse");
    let overlaps = node_overlaps(
        &bt.superpoints,
        &bt.dense_points,
        pt,
        &bs.superpoints,
        &bs.dense_points,
        ps,
        t_target_source,
        r,
    );
    let coarse_loss = circle_loss(f_t, f_s, &overlaps, &cfg.circle)?;
    let spread = FeatureSpread::measure(f_t, f_s, &overlaps)?;
    let pairs = sample_fine_targets(&overlaps, cfg.fine_min_overlap, cfg.fine_max_pairs, seed);
    drop(span);
    lap("coarse");
    let mut fine = None;
    if !pairs.is_empty() {
        let (ti, si): (Vec<u32>, Vec<u32>) = pairs.iter().map(|p| (p.0, p.1)).unzip();
        let assigned = model.forward_fine(&coarse, &ti, &si)?;
        let _span = profile::span("loss_fine");
        let (mt, ms) = (&assigned.target_masks, &assigned.source_masks);
        let pts = |p: &Patches, dense: &[[f32; 3]], nodes: &[u32]| -> Vec<[f32; 3]> {
            let all = patch_points(p, dense);
            nodes
                .iter()
                .flat_map(|&j| all[j as usize * k..(j as usize + 1) * k].to_vec())
                .collect()
        };
        let (xt, xs) = (
            pts(pt, &bt.dense_points, &ti),
            pts(ps, &bs.dense_points, &si),
        );
        let labels = FineLabels::new(
            PatchPoints {
                points: &xt,
                masks: mt,
            },
            PatchPoints {
                points: &xs,
                masks: ms,
            },
            k,
            t_target_source,
            r as f64,
        );
        fine = fine_loss(&assigned.log_assign, &labels)?;
    }
    lap("fine");
    let (c_val, f_val) = (scalar(&coarse_loss)?, scalar(&fine)?);
    let total = match (coarse_loss, fine) {
        (Some(c), Some(f)) => ((c * cfg.weight_coarse)? + (f * cfg.weight_fine)?)?,
        (Some(c), None) => (c * cfg.weight_coarse)?,
        (None, Some(f)) => (f * cfg.weight_fine)?,
        (None, None) => return Ok(None),
    };
    Ok(Some(StepLosses {
        total,
        coarse: c_val,
        fine: f_val,
        gt_pairs: overlaps.len(),
        fine_pairs: pairs.len(),
        superpoints: [bt.superpoints.len(), bs.superpoints.len()],
        forward_ms,
        spread,
    }))
}
