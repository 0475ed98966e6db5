//! RKDL: saliency-filtered coarse-to-fine matching (docs/method.md §9).
//!
//! ```text
//! dense feats ─► dense saliency ─► patch saliency ─┐
//! FEDL feats ─► superpoint matching (dual norm, top feat, top saliency)
//!            ─► patch Sinkhorn (learnable slack) ─► mutual top-k ─► top feat ─► top saliency
//! ```

mod config;
mod error;
mod fine_matching;
mod matcher;
mod patches;
mod saliency;
mod sinkhorn;
mod sinkhorn_candle;
mod superpoint_matching;
mod train;

pub use config::{RkdlConfig, SamplingPlan};
pub use error::RkdlError;
pub use matcher::{Rkdl, RkdlCloud, RkdlOutput};
pub use patches::{point_to_node_partition, Patches};
pub use sinkhorn::{log_optimal_transport, log_optimal_transport_batch, OtProblem};
pub use sinkhorn_candle::log_optimal_transport_t;
pub use superpoint_matching::{match_superpoints, matching_scores, SuperpointMatch};
pub use train::{PatchAssignment, PatchSide};
