//! Errors of the pose estimators.

use thiserror::Error;

/// Why a pose could not be estimated. Never a NaN transform: every failure is one of these.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum PoseError {
    /// Fewer correspondences than the estimator needs.
    #[error("{estimator}: need at least {needed} correspondences, got {got}")]
    TooFewPoints {
        estimator: &'static str,
        needed: usize,
        got: usize,
    },
    /// The columns of the input have different lengths.
    #[error("{what}: lengths differ ({len_a} vs {len_b})")]
    LengthMismatch {
        what: &'static str,
        len_a: usize,
        len_b: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("non-finite coordinate in {what} at index {index}")]
    NonFinitePoint { what: &'static str, index: usize },
    /// A weight is negative, NaN or infinite.
    #[error("invalid weight {value} at index {index} (weights must be finite and >= 0)")]
    InvalidWeight { index: usize, value: f32 },
    /// All weights are zero.
    #[error("all {count} weights are zero")]
    ZeroWeights { count: usize },
    /// The points are coincident or collinear: the rotation is not determined.
    #[error(
        "degenerate configuration (coincident or collinear points): singular values of H \
         {singular_values:?}"
    )]
    Degenerate { singular_values: [f64; 3] },
    /// RANSAC found no sample that passed the checks.
    #[error("ransac: no valid hypothesis in {iterations} iterations")]
    NoValidHypothesis { iterations: usize },
    /// A configuration value is out of range.
    #[error("invalid config: {0}")]
    InvalidConfig(String),
    /// An unknown estimator name.
    #[error("unknown estimator {0:?} (expected one of: svd, lgr, ransac)")]
    UnknownEstimator(String),
}
