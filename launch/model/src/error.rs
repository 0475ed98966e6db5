//! Errors of model configuration, construction and weight files.

use std::path::PathBuf;

use thiserror::Error;

#[derive(Debug, Error)]
pub enum ModelError {
    #[error(
        "unknown model preset {name:?} (known: {})",
        crate::config::PRESETS.iter().map(|p| p.name).collect::<Vec<_>>().join(", ")
    )]
    UnknownPreset { name: String },
    #[error("{origin}: {msg}")]
    ConfigParse { origin: String, msg: String },
    #[error("model config {name:?}: {reason}")]
    Config { name: String, reason: String },
    /// A config that parses but does not validate; `origin` names the file or preset.
    #[error("{origin}: {source}")]
    InvalidConfig {
        origin: String,
        #[source]
        source: Box<ModelError>,
    },
    #[error("{}: cannot read weights: {msg}", path.display())]
    WeightsFile { path: PathBuf, msg: String },
    /// The bytes are not the ones recorded (a `.sha256` sidecar, or the MODEL_CARD of an
    /// embedded model): truncated, altered, or another file.
    #[error("{}: sha256 {found} is not the recorded {expected} ({record}): refusing altered or truncated weights", path.display())]
    Checksum {
        path: PathBuf,
        expected: String,
        found: String,
        record: String,
    },
    #[error("{}: tensor {name:?} is missing", path.display())]
    MissingTensor { path: PathBuf, name: String },
    #[error("{}: tensor {name:?} has shape {found:?}, the model expects {expected:?}", path.display())]
    ShapeMismatch {
        path: PathBuf,
        name: String,
        expected: Vec<usize>,
        found: Vec<usize>,
    },
    #[error("{}: tensor {name:?} is not part of the {preset:?} model", path.display())]
    UnexpectedTensor {
        path: PathBuf,
        name: String,
        preset: String,
    },
    #[error(transparent)]
    Backbone(#[from] d3former_backbone::BackboneError),
    #[error(transparent)]
    Fedl(#[from] d3former_fedl::FedlError),
    #[error(transparent)]
    Rkdl(#[from] d3former_rkdl::RkdlError),
    #[error(transparent)]
    Geometry(#[from] d3former_common::geometry::GeometryError),
    #[error("tensor op: {0}")]
    Candle(#[from] candle_core::Error),
}
