//! d3former pose stage: weighted SVD (Kabsch), LGR and RANSAC (docs/method.md §10).
//!
//! All estimators take [`d3former_common::Correspondences`] and return a
//! [`RegistrationResult`] holding `T_target_source`; failures are typed [`PoseError`]s,
//! never NaN transforms. Parallel with rayon and deterministic on any thread count.
//!
//! ```text
//! weighted_svd(&src, &tgt, Some(&weights))?                       -> Transform
//! Ransac::new(RansacConfig::indoor())?.forward(&correspondences)? -> RegistrationResult
//! Lgr::new(LgrConfig::outdoor())?.forward(&correspondences)?      -> RegistrationResult
//! "lgr".parse::<Estimator>()?.estimate(&correspondences, &EstimatorConfig::indoor())?
//! ```

mod error;
mod estimator;
mod input;
mod lgr;
mod ransac;
mod residual;
mod result;
mod svd;
#[cfg(test)]
mod testutil;

pub use error::PoseError;
pub use estimator::{Estimator, EstimatorConfig, SvdConfig};
pub use lgr::{Lgr, LgrConfig};
pub use ransac::{Ransac, RansacConfig};
pub use result::RegistrationResult;
pub use svd::{to_transform, weighted_svd};
