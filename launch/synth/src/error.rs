//! Errors of the generator.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Scan {
        path: PathBuf,
        source: d3former_common::io::ScanError,
    },
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("geometry: {0}")]
    Geometry(#[from] d3former_common::geometry::GeometryError),
}

impl SynthError {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        SynthError::Io {
            path: path.into(),
            source,
        }
    }
}

pub type Result<T> = std::result::Result<T, SynthError>;
