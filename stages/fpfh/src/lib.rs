//! The classical registration front end: FPFH descriptors (Rusu et al. 2009, as
//! Open3D computes them) and mutual nearest-neighbour matching in feature space.
//!
//! ```text
//! Fpfh::new(FpfhConfig::indoor(0.05))?  ->  describe(&cloud) per cloud  ->  match_descriptors(&src, &tgt)
//! ```
//! The result is a [`Correspondences`](d3former_common::Correspondences) set for the pose
//! stage (RANSAC). Nearest neighbours come from brute force for small problems and from a
//! kd-forest (approximate, `O(n log n)`) for large ones ([`NnConfig`]). Everything runs in
//! parallel with rayon and is deterministic.

mod config;
mod describe;
mod error;
mod forest;
mod histogram;
mod matching;
mod nearest;
mod pair;
mod search;

pub use config::FpfhConfig;
pub use describe::{Described, Fpfh};
pub use error::FpfhError;
pub use histogram::{FPFH_BINS, FPFH_BINS_PER_FEATURE};
pub use matching::{match_descriptors, match_descriptors_with};
pub use search::{ForestParams, NnConfig, NnMode};

#[cfg(test)]
mod tests;
