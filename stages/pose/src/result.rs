//! The result every estimator returns.

use d3former_common::Transform;
use serde::{Deserialize, Serialize};

/// The outcome of a registration (modelled on small_gicp's `RegistrationResult`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RegistrationResult {
    /// Maps source points into the target frame.
    pub t_target_source: Transform,
    /// Correspondences whose residual `|T src - tgt|` is below the estimator's threshold.
    pub num_inliers: usize,
    /// Root mean square residual over those inliers (metres); 0 when there are none.
    pub inlier_rmse_m: f64,
    /// Correspondences the estimator saw.
    pub num_correspondences: usize,
    /// Hypotheses generated (RANSAC iterations, LGR patches tried, 1 for SVD).
    pub num_hypotheses: usize,
    /// Hypotheses that passed the sample checks and were scored.
    pub num_hypotheses_scored: usize,
    /// Refinement steps applied after the best hypothesis was chosen.
    pub refine_iters: usize,
}
