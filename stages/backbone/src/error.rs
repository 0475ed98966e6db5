//! Errors of the backbone stage.

use std::path::PathBuf;

/// Everything the backbone can fail on: tensor errors, a config that cannot build a
/// model, a pyramid that does not fit the model, an unreadable kernel file.
#[derive(Debug, thiserror::Error)]
pub enum BackboneError {
    #[error("tensor error: {0}")]
    Candle(#[from] candle_core::Error),
    #[error("invalid backbone config: {0}")]
    Config(String),
    #[error("pyramid does not fit the backbone: {0}")]
    Pyramid(String),
    #[error("{path}: {msg}")]
    File { path: PathBuf, msg: String },
}

pub type Result<T> = std::result::Result<T, BackboneError>;
