//! RKDL configuration and the paper's Table 1 sampling plans (docs/method.md §9).

use serde::{Deserialize, Serialize};

use crate::RkdlError;

/// How many matches survive each filter, chosen by the number of final samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SamplingPlan {
    /// Final correspondences (250, 500, 1000, 2500, 5000).
    pub samples: usize,
    /// Superpoint matches kept by dual-normalised score (256).
    pub superpoint_feat: usize,
    /// ... of which kept by superpoint saliency `s_i + s_j`.
    pub superpoint_saliency: usize,
    /// Mutual top-k of the dense matching.
    pub dense_k: usize,
    /// Dense correspondences kept by confidence (`None` = all).
    pub dense_feat: Option<usize>,
    /// ... of which kept by point saliency `s_i + s_j`.
    pub dense_saliency: usize,
}

impl SamplingPlan {
    /// Table 1 of D3Former, one row per supported `samples` value.
    pub const TABLE1: [SamplingPlan; 5] = [
        SamplingPlan {
            samples: 250,
            superpoint_feat: 256,
            superpoint_saliency: 128,
            dense_k: 1,
            dense_feat: Some(500),
            dense_saliency: 250,
        },
        SamplingPlan {
            samples: 500,
            superpoint_feat: 256,
            superpoint_saliency: 128,
            dense_k: 1,
            dense_feat: Some(750),
            dense_saliency: 500,
        },
        SamplingPlan {
            samples: 1000,
            superpoint_feat: 256,
            superpoint_saliency: 192,
            dense_k: 2,
            dense_feat: Some(1500),
            dense_saliency: 1000,
        },
        SamplingPlan {
            samples: 2500,
            superpoint_feat: 256,
            superpoint_saliency: 256,
            dense_k: 2,
            dense_feat: Some(3500),
            dense_saliency: 2500,
        },
        SamplingPlan {
            samples: 5000,
            superpoint_feat: 256,
            superpoint_saliency: 256,
            dense_k: 3,
            dense_feat: None,
            dense_saliency: 5000,
        },
    ];

    /// The Table 1 row for `samples`.
    pub fn for_samples(samples: usize) -> Result<Self, RkdlError> {
        Self::TABLE1
            .iter()
            .find(|p| p.samples == samples)
            .copied()
            .ok_or(RkdlError::Samples { samples })
    }
}

/// RKDL configuration. Defaults are the `3dmatch` preset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RkdlConfig {
    /// Default number of final correspondences (a Table 1 row); `--samples` overrides.
    pub samples: usize,
    /// The saliency re-filtering of superpoint and dense matches. Off gives
    /// GeoTransformer's matching (models [A] / [B]): superpoint matches by score
    /// only, then the `samples` most confident dense correspondences.
    pub saliency_filter: bool,
    /// Dense points per patch (64 3DMatch, 128 KITTI).
    pub num_points_in_patch: usize,
    /// Sinkhorn iterations (100).
    pub num_sinkhorn_iterations: usize,
    /// Minimum matching confidence of a dense correspondence (0.05).
    pub confidence_threshold: f32,
    /// Mutual (true) or one-sided top-k.
    pub mutual: bool,
    /// Dual normalisation of the superpoint scores (true).
    pub dual_normalization: bool,
}

/// GeoTransformer's 3DMatch numbers (`configs/3dmatch.toml` writes the same); the named
/// presets are the model config TOMLs in `configs/`.
impl Default for RkdlConfig {
    fn default() -> Self {
        Self {
            samples: 5000,
            saliency_filter: true,
            num_points_in_patch: 64,
            num_sinkhorn_iterations: 100,
            confidence_threshold: 0.05,
            mutual: true,
            dual_normalization: true,
        }
    }
}

impl RkdlConfig {
    pub fn validate(&self) -> Result<(), RkdlError> {
        SamplingPlan::for_samples(self.samples)?;
        if self.num_points_in_patch == 0 {
            return Err(RkdlError::Config {
                reason: "num_points_in_patch must be positive".into(),
            });
        }
        if !(self.confidence_threshold.is_finite() && self.confidence_threshold >= 0.0) {
            return Err(RkdlError::Config {
                reason: format!("confidence_threshold {}", self.confidence_threshold),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table1_rows() {
        let p = SamplingPlan::for_samples(1000).unwrap();
        assert_eq!(
            (
                p.superpoint_saliency,
                p.dense_k,
                p.dense_feat,
                p.dense_saliency
            ),
            (192, 2, Some(1500), 1000)
        );
        assert_eq!(SamplingPlan::for_samples(5000).unwrap().dense_feat, None);
        assert!(matches!(
            SamplingPlan::for_samples(300),
            Err(RkdlError::Samples { samples: 300 })
        ));
        let c: RkdlConfig = toml::from_str("samples = 250\nnum_points_in_patch = 128").unwrap();
        assert_eq!(
            (c.samples, c.num_points_in_patch, c.num_sinkhorn_iterations),
            (250, 128, 100)
        );
    }
}
