//! Shared foundation of d3former: point clouds, scan I/O, geometry (voxel grid,
//! kd-tree neighbourhoods, normals, the KPConv pyramid), benchmark metrics and the
//! types that stages exchange.
//!
//! Conventions (see `docs/method.md`): transforms are `T_target_source` (maps source
//! points into the target frame), metres, `f32` storage, `f64` pose math.

pub mod alloc;
#[cfg(feature = "candle")]
pub mod candle_ops;
pub mod cloud;
pub mod correspondence;
pub mod geometry;
pub mod io;
pub mod metrics;
#[cfg(feature = "candle")]
pub mod nn;
pub mod profile;
pub mod saliency;
pub mod threads;

pub use cloud::{PointCloud, Transform};
pub use correspondence::Correspondences;
