//! The pipeline graph: which stage processes run for a method and which channels connect them.
//!
//! ```text
//! fpfh:    source --clouds--> describe (per cloud, replicas) --features--+
//!          source --pairs-------------------------------------------------+--> match (join by id)
//!          match --corr--> pose --results--> sink --done--> source
//! learned: source --clouds--> backbone (per cloud, replicas) --backbone--+------------------+
//!          source --pairs--------------------------------------------------+--> fedl (join)   |
//!          fedl --fedl (FEDL's superpoint feats, per pair)--> rkdl (join with the dense half) <-+
//!          rkdl --corr--> pose --results--> sink --done--> source
//! ```
//! The `backbone` channel has two subscribers: `fedl` reads the superpoint half, `rkdl` the
//! dense half (points, features, neighbours) of the same zero-copy samples.
//! Control: the supervisor publishes `Resend` on `control` (read by the source).

use d3former_msg::{Qos, StageId};

use d3former_model::Method;

pub const CLOUDS: &str = "clouds";
pub const PAIRS: &str = "pairs";
pub const FEATURES: &str = "features";
pub const BACKBONE: &str = "backbone";
pub const FEDL: &str = "fedl";
pub const CORR: &str = "corr";
pub const RESULTS: &str = "results";
pub const DONE: &str = "done";
pub const CONTROL: &str = "control";

/// Stage processes of the classical path, in start order (consumers before producers).
pub const FPFH_STAGES: [StageId; 5] = [
    StageId::Sink,
    StageId::Pose,
    StageId::Match,
    StageId::Describe,
    StageId::Source,
];

/// Stage processes of the learned path, in start order.
pub const LEARNED_STAGES: [StageId; 6] = [
    StageId::Sink,
    StageId::Pose,
    StageId::Rkdl,
    StageId::Fedl,
    StageId::Backbone,
    StageId::Source,
];

/// The stage list of a method.
pub fn stages_for(method: Method) -> &'static [StageId] {
    match method {
        Method::Fpfh => &FPFH_STAGES,
        Method::Learned => &LEARNED_STAGES,
    }
}

/// The QoS of a channel: the run's QoS for data channels; small control channels are always
/// lossless and deep enough never to block their sender.
pub fn qos_for(channel: &str, run: Qos) -> Qos {
    match channel {
        DONE | CONTROL => Qos {
            buffer: 256,
            lossless: true,
            initial_max_bytes: 4096,
            ..run
        },
        _ => run,
    }
}
