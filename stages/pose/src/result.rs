//! The result every estimator returns.

use d3former_common::Transform;

/// The outcome of a registration (modelled on small_gicp's `RegistrationResult`).
#[derive(Clone, Debug, PartialEq)]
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

impl RegistrationResult {
    /// `t_target_source` as four rows of four numbers (for JSON output).
    pub fn t_target_source_rows(&self) -> [[f64; 4]; 4] {
        let m = &self.t_target_source;
        std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
    }
}
