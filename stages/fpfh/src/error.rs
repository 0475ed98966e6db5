//! Errors of the FPFH stage.

use d3former_common::geometry::GeometryError;
use thiserror::Error;

#[derive(Clone, Debug, Error, PartialEq)]
pub enum FpfhError {
    #[error("invalid FPFH config: {reason}")]
    InvalidConfig { reason: String },
    #[error(transparent)]
    Geometry(#[from] GeometryError),
}
