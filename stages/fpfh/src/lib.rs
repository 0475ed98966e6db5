//! The classical registration front end: FPFH descriptors (Rusu et al. 2009, as
//! Open3D computes them) and mutual nearest-neighbour matching in feature space.
//!
//! ```text
//! Fpfh::new(FpfhConfig::indoor(0.05))?  ->  describe(&cloud) per cloud  ->  match_descriptors(&src, &tgt)
//! ```
//! The result is a [`Correspondences`](d3former_common::Correspondences) set for the pose
//! stage (RANSAC). Everything runs in parallel with rayon and is deterministic.

mod config;
mod describe;
mod error;
mod histogram;
mod matching;
mod nearest;
mod pair;

pub use config::FpfhConfig;
pub use describe::{Described, Fpfh};
pub use error::FpfhError;
pub use histogram::{FPFH_BINS, FPFH_BINS_PER_FEATURE};
pub use matching::match_descriptors;

#[cfg(test)]
mod tests;
