//! The pose stage: `PoseEstimator::estimate` (what `Registrar::estimate` calls) per pair's
//! correspondences.

use d3former_common::Correspondences;
use d3former_model::PoseEstimator;
use d3former_msg::{MsgError, MsgView, TensorPublisher};
use d3former_pose::RegistrationResult;

use crate::codec::{decode_corr, send_result, Envelope};
use crate::dag::{CORR, RESULTS};
use crate::node::{self, Clouds, Node};
use crate::stage_ctx::StageCtx;

pub fn run(ctx: StageCtx) -> anyhow::Result<()> {
    let (opts, scene) = ctx.spec.register_options()?;
    // The estimator alone: no front end, no model to load here.
    node::run(ctx, Pose(PoseEstimator::new(&opts, scene)))
}

/// Correspondences in, `T_target_source` out.
struct Pose(PoseEstimator);

impl Node for Pose {
    type Input = Correspondences;
    type Output = RegistrationResult;
    const INPUT: &'static str = CORR;
    const JOIN: Option<&'static str> = None;
    const OUTPUT: &'static str = RESULTS;

    fn decode(view: &MsgView<'_>) -> Result<Correspondences, MsgError> {
        decode_corr(view)
    }

    fn process(
        &self,
        corr: Correspondences,
        _: Option<Clouds<'_>>,
    ) -> anyhow::Result<RegistrationResult> {
        self.0.estimate(&corr)
    }

    fn send(
        out: &TensorPublisher,
        env: Envelope<'_>,
        r: &RegistrationResult,
    ) -> Result<(), MsgError> {
        send_result(out, env, r)
    }
}
