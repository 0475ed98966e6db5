//! RKDL errors.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum RkdlError {
    #[error("--samples {samples} is not a row of Table 1 (250, 500, 1000, 2500, 5000)")]
    Samples { samples: usize },
    #[error("invalid RKDL config: {reason}")]
    Config { reason: String },
    #[error("RKDL {cloud} input: {reason}")]
    Input { cloud: &'static str, reason: String },
    #[error("RKDL saliency: {0}")]
    Saliency(#[from] d3former_common::saliency::SaliencyError),
    #[error("RKDL geometry: {0}")]
    Geometry(#[from] d3former_common::geometry::GeometryError),
    #[error("RKDL tensor op: {0}")]
    Candle(#[from] candle_core::Error),
}
