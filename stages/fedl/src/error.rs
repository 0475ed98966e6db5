//! FEDL errors.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum FedlError {
    #[error("invalid FEDL config: {reason}")]
    Config { reason: String },
    #[error("FEDL {cloud} input: {reason}")]
    Input { cloud: &'static str, reason: String },
    #[error("FEDL saliency: {0}")]
    Saliency(#[from] d3former_common::saliency::SaliencyError),
    #[error("FEDL tensor op: {0}")]
    Candle(#[from] candle_core::Error),
}
