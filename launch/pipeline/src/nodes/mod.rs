//! The stage processes, one file per process (named after it), each a [`crate::node::Node`]
//! run by the one loop in `node.rs`; [`run`] picks the node for a stage id.

mod describe;
mod fedl;
mod matching;
mod pose;
mod rkdl;
mod sink;
mod source;

use d3former_msg::StageId;

use crate::stage_ctx::StageCtx;

/// Runs stage `stage` of the pipeline in this process until its inputs close.
pub fn run(stage: StageId, ctx: StageCtx) -> anyhow::Result<()> {
    match stage {
        StageId::Source => source::run(ctx),
        StageId::Describe => describe::run(ctx),
        StageId::Match => matching::run(ctx),
        StageId::Pose => pose::run(ctx),
        StageId::Sink => sink::run(ctx),
        StageId::Backbone => describe::run_backbone(ctx),
        StageId::Fedl => fedl::run(ctx),
        StageId::Rkdl => rkdl::run(ctx),
        other => anyhow::bail!("stage {} is not wired into the pipeline yet", other.name()),
    }
}
