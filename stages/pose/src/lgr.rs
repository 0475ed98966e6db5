//! Local-to-global registration (LGR, GeoTransformer; docs/method.md §10).
//!
//! One weighted-SVD hypothesis per superpoint match (`Correspondences::patch`) with at
//! least `min_patch_correspondences` correspondences (weights = confidence); each is scored
//! by the number of ALL correspondences within the acceptance radius; the best (ties: lowest
//! patch id) is refined by `refine_iters` weighted SVDs with weights
//! `confidence * [residual < radius]`. With no usable patch, the start is a weighted SVD
//! over all correspondences.

use d3former_common::Correspondences;
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::PoseError;
use crate::residual::{inlier_stats, Motion32, Soa};
use crate::result::RegistrationResult;
use crate::svd::{to_transform, weighted_kabsch};

/// `(inliers, R, t)` of one patch's hypothesis.
type Hypothesis = (usize, Matrix3<f64>, Vector3<f64>);

/// LGR settings. Defaults are the indoor (3DMatch) preset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LgrConfig {
    /// Residual bound for scoring and refinement (metres). Default 0.1 (0.6 outdoor).
    pub acceptance_radius_m: f64,
    /// Weighted-SVD refinements of the best hypothesis. Default 5.
    pub refine_iters: usize,
    /// Correspondences a patch needs to give a hypothesis (>= 3). Default 3.
    pub min_patch_correspondences: usize,
}

impl Default for LgrConfig {
    fn default() -> Self {
        Self::indoor()
    }
}

impl LgrConfig {
    /// 3DMatch / 3DLoMatch: 0.1 m acceptance radius.
    pub fn indoor() -> Self {
        Self {
            acceptance_radius_m: 0.1,
            refine_iters: 5,
            min_patch_correspondences: 3,
        }
    }

    /// KITTI: 0.6 m acceptance radius.
    pub fn outdoor() -> Self {
        Self {
            acceptance_radius_m: 0.6,
            ..Self::indoor()
        }
    }
}

/// A configured LGR estimator.
#[derive(Clone, Debug)]
pub struct Lgr {
    config: LgrConfig,
}

impl Lgr {
    pub fn new(config: LgrConfig) -> Result<Self, PoseError> {
        if !(config.acceptance_radius_m > 0.0 && config.acceptance_radius_m.is_finite()) {
            return Err(PoseError::InvalidConfig(format!(
                "lgr acceptance_radius_m {}",
                config.acceptance_radius_m
            )));
        }
        if config.min_patch_correspondences < 3 {
            return Err(PoseError::InvalidConfig(format!(
                "lgr min_patch_correspondences {} < 3",
                config.min_patch_correspondences
            )));
        }
        Ok(Self { config })
    }

    pub fn config(&self) -> &LgrConfig {
        &self.config
    }

    /// Estimates `T_target_source`.
    ///
    /// # Shapes
    /// `corr.src`, `corr.tgt`: `[n, 3]`; `corr.weights`, `corr.patch`: `[n]`; n >= 3.
    pub fn forward(&self, corr: &Correspondences) -> Result<RegistrationResult, PoseError> {
        let c = &self.config;
        crate::input::validate(corr, "lgr", 3)?;
        let n = corr.len();
        let soa = Soa::new(&corr.src, &corr.tgt);
        let radius2_64 = c.acceptance_radius_m * c.acceptance_radius_m;
        let radius2 = radius2_64 as f32;

        let patches = group_by_patch(&corr.patch, c.min_patch_correspondences);
        let num_patches = patches.len();
        // One hypothesis per usable patch, in ascending patch order: (inliers, R, t).
        let hypotheses: Vec<Option<Hypothesis>> = patches
            .par_iter()
            .map(|idx| {
                let src: Vec<[f32; 3]> = idx.iter().map(|&i| corr.src[i]).collect();
                let tgt: Vec<[f32; 3]> = idx.iter().map(|&i| corr.tgt[i]).collect();
                let w: Vec<f32> = idx.iter().map(|&i| corr.weights[i]).collect();
                let (r, t) = weighted_kabsch(&src, &tgt, Some(&w)).ok()?;
                let inliers = soa.count_range(&Motion32::new(&r, &t), radius2, 0, n);
                Some((inliers, r, t))
            })
            .collect();
        let num_scored = hypotheses.iter().flatten().count();
        // Most inliers; ties keep the first (lowest patch id).
        let best = hypotheses
            .into_iter()
            .flatten()
            .fold(None, |acc: Option<Hypothesis>, h| match acc {
                Some(a) if a.0 >= h.0 => Some(a),
                _ => Some(h),
            });
        let (mut r, mut t) = match best {
            Some((_, r, t)) => (r, t),
            None => weighted_kabsch(&corr.src, &corr.tgt, Some(&corr.weights))?,
        };

        let mut refine_iters = 0;
        for _ in 0..c.refine_iters {
            let res2 = soa.residuals2(&r, &t);
            let w: Vec<f32> = (0..n)
                .map(|i| {
                    if res2[i] < radius2_64 {
                        corr.weights[i]
                    } else {
                        0.0
                    }
                })
                .collect();
            match weighted_kabsch(&corr.src, &corr.tgt, Some(&w)) {
                Ok((r2, t2)) => (r, t) = (r2, t2),
                Err(_) => break,
            }
            refine_iters += 1;
        }
        let (num_inliers, inlier_rmse_m) =
            inlier_stats(&soa.residuals2(&r, &t), c.acceptance_radius_m);
        Ok(RegistrationResult {
            t_target_source: to_transform(&r, &t),
            num_inliers,
            inlier_rmse_m,
            num_correspondences: n,
            num_hypotheses: num_patches.max(1),
            num_hypotheses_scored: num_scored,
            refine_iters,
        })
    }
}

/// Correspondence indices per patch id, ascending by id, keeping patches with at least
/// `min_len` correspondences.
fn group_by_patch(patch: &[u32], min_len: usize) -> Vec<Vec<usize>> {
    let mut order: Vec<usize> = (0..patch.len()).collect();
    order.sort_by_key(|&i| (patch[i], i));
    let mut groups: Vec<(u32, Vec<usize>)> = Vec::new();
    for i in order {
        match groups.last_mut() {
            Some((p, idx)) if *p == patch[i] => idx.push(i),
            _ => groups.push((patch[i], vec![i])),
        }
    }
    groups
        .into_iter()
        .map(|(_, idx)| idx)
        .filter(|idx| idx.len() >= min_len)
        .collect()
}

#[cfg(test)]
mod tests;
