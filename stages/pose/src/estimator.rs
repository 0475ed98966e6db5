//! Pick an estimator by name: `svd`, `lgr` or `ransac`.

use std::fmt;
use std::str::FromStr;

use d3former_common::Correspondences;
use serde::{Deserialize, Serialize};

use crate::error::PoseError;
use crate::lgr::{Lgr, LgrConfig};
use crate::ransac::{Ransac, RansacConfig};
use crate::residual::{inlier_stats, Soa};
use crate::result::RegistrationResult;
use crate::svd::{to_transform, weighted_kabsch};

/// Settings of the plain weighted SVD over all correspondences.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SvdConfig {
    /// Residual bound used only to report inliers (metres). Default 0.1 (0.6 outdoor).
    pub inlier_threshold_m: f64,
}

impl Default for SvdConfig {
    fn default() -> Self {
        Self {
            inlier_threshold_m: 0.1,
        }
    }
}

/// The settings of every estimator; [`Estimator`] picks which one runs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EstimatorConfig {
    pub svd: SvdConfig,
    pub lgr: LgrConfig,
    pub ransac: RansacConfig,
}

impl EstimatorConfig {
    /// 3DMatch / 3DLoMatch presets (the default).
    pub fn indoor() -> Self {
        Self::default()
    }

    /// KITTI presets.
    pub fn outdoor() -> Self {
        Self {
            svd: SvdConfig {
                inlier_threshold_m: 0.6,
            },
            lgr: LgrConfig::outdoor(),
            ransac: RansacConfig::outdoor(),
        }
    }
}

/// Which pose estimator to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Estimator {
    /// One weighted SVD over all correspondences (weights = confidence).
    Svd,
    /// Local-to-global registration over superpoint-match patches.
    #[default]
    Lgr,
    /// RANSAC with edge-length checks.
    Ransac,
}

impl Estimator {
    pub const ALL: [Estimator; 3] = [Estimator::Svd, Estimator::Lgr, Estimator::Ransac];

    pub fn name(self) -> &'static str {
        match self {
            Estimator::Svd => "svd",
            Estimator::Lgr => "lgr",
            Estimator::Ransac => "ransac",
        }
    }

    /// Runs the chosen estimator with its part of `config`.
    ///
    /// # Shapes
    /// `corr`: n correspondences (`src`, `tgt` `[n, 3]`, `weights`, `patch` `[n]`).
    pub fn estimate(
        self,
        corr: &Correspondences,
        config: &EstimatorConfig,
    ) -> Result<RegistrationResult, PoseError> {
        match self {
            Estimator::Svd => svd_estimate(corr, &config.svd),
            Estimator::Lgr => Lgr::new(config.lgr.clone())?.forward(corr),
            Estimator::Ransac => Ransac::new(config.ransac.clone())?.forward(corr),
        }
    }
}

fn svd_estimate(
    corr: &Correspondences,
    config: &SvdConfig,
) -> Result<RegistrationResult, PoseError> {
    crate::input::validate(corr, "svd", 3)?;
    let (r, t) = weighted_kabsch(&corr.src, &corr.tgt, Some(&corr.weights))?;
    let res2 = Soa::new(&corr.src, &corr.tgt).residuals2(&r, &t);
    let (num_inliers, inlier_rmse_m) = inlier_stats(&res2, config.inlier_threshold_m);
    Ok(RegistrationResult {
        t_target_source: to_transform(&r, &t),
        num_inliers,
        inlier_rmse_m,
        num_correspondences: corr.len(),
        num_hypotheses: 1,
        num_hypotheses_scored: 1,
        refine_iters: 0,
    })
}

impl fmt::Display for Estimator {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Estimator {
    type Err = PoseError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "svd" => Ok(Estimator::Svd),
            "lgr" => Ok(Estimator::Lgr),
            "ransac" => Ok(Estimator::Ransac),
            _ => Err(PoseError::UnknownEstimator(s.to_string())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{random_pose, synthetic};

    #[test]
    fn names_round_trip() {
        for e in Estimator::ALL {
            assert_eq!(e.name().parse::<Estimator>().unwrap(), e);
        }
        assert_eq!("RANSAC".parse::<Estimator>().unwrap(), Estimator::Ransac);
        assert!(matches!(
            "icp".parse::<Estimator>(),
            Err(PoseError::UnknownEstimator(_))
        ));
    }

    #[test]
    fn every_estimator_recovers_clean_pose() {
        let t_gt = random_pose(31, 1.0);
        let corr = synthetic(4, &t_gt, 300, 1.0, 0.0);
        let mut cfg = EstimatorConfig::indoor();
        cfg.ransac.iterations = 500;
        for e in Estimator::ALL {
            let res = e.estimate(&corr, &cfg).unwrap();
            assert!((res.t_target_source - t_gt).abs().max() < 1e-5, "{e}");
            assert_eq!(res.num_inliers, 300, "{e}");
        }
        let outdoor = EstimatorConfig::outdoor();
        assert_eq!(outdoor.ransac.sample_size, 4);
        assert_eq!(outdoor.lgr.acceptance_radius_m, 0.6);
    }
}
