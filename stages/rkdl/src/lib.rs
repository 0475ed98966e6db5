//! RKDL: saliency-filtered coarse-to-fine matching (docs/method.md §9).
//!
//! ```text
//! dense feats ─► dense saliency ─► patch saliency ─┐
//! FEDL feats ─► superpoint matching (dual norm, top feat, top saliency)
//!            ─► patch Sinkhorn (learnable slack) ─► mutual top-k ─► top feat ─► top saliency
//! ```

pub mod config;
mod error;
pub mod fine_matching;
mod matcher;
pub mod patches;
pub mod saliency;
pub mod sinkhorn;
pub mod sinkhorn_candle;
pub mod superpoint_matching;
mod train;

pub use config::{RkdlConfig, SamplingPlan};
pub use error::RkdlError;
pub use matcher::{Rkdl, RkdlCloud, RkdlOutput};
pub use patches::{point_to_node_partition, Patches};
pub use sinkhorn::{log_optimal_transport, log_optimal_transport_batch, OtProblem};
pub use sinkhorn_candle::log_optimal_transport_t;
pub use superpoint_matching::{match_superpoints, matching_scores, SuperpointMatch};
pub use train::{PatchAssignment, PatchSide};
