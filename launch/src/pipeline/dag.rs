//! The pipeline graph: which stage processes run for a method and which channels connect them.
//!
//! ```text
//! fpfh:    source --clouds--> describe (per cloud, replicas) --features--+
//!          source --pairs-------------------------------------------------+--> match (join by id)
//!          match --corr--> pose --results--> sink --done--> source
//! learned: source --clouds--> backbone --features--> fedl (join) --fedl--> rkdl (+ features) --corr--> pose ...
//! ```
//! Control: the supervisor publishes `Resend` on `control` (read by the source).

use d3former_common::msg::{Qos, StageId};

pub const CLOUDS: &str = "clouds";
pub const PAIRS: &str = "pairs";
pub const FEATURES: &str = "features";
pub const CORR: &str = "corr";
pub const RESULTS: &str = "results";
pub const DONE: &str = "done";
pub const CONTROL: &str = "control";

/// Stage processes of the classical path, in start order (consumers before producers).
pub const FPFH_STAGES: [StageId; 5] = [StageId::Sink, StageId::Pose, StageId::Match, StageId::Describe, StageId::Source];

/// Stage processes of the learned path (not wired yet: the model crates' stage functions land later).
pub const LEARNED_STAGES: [StageId; 6] =
    [StageId::Sink, StageId::Pose, StageId::Rkdl, StageId::Fedl, StageId::Backbone, StageId::Source];

/// The stage list for a method name.
pub fn stages_for(method: &str) -> anyhow::Result<&'static [StageId]> {
    match method {
        "fpfh" => Ok(&FPFH_STAGES),
        "learned" => anyhow::bail!(
            "the learned pipeline (backbone -> fedl -> rkdl processes) is not wired yet: use --method fpfh"
        ),
        other => anyhow::bail!("unknown method {other:?}"),
    }
}

/// The QoS of a channel: the run's QoS for data channels; small control channels are always
/// lossless and deep enough never to block their sender.
pub fn qos_for(channel: &str, run: Qos) -> Qos {
    match channel {
        DONE | CONTROL => Qos { buffer: 256, lossless: true, initial_max_bytes: 4096, ..run },
        _ => run,
    }
}
