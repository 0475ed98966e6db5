//! The `match` stage (FPFH): a pair's announcement + both clouds' FPFH features ->
//! `Registrar::correspond` -> correspondences on `corr`.

use d3former_common::Correspondences;
use d3former_model::Registrar;
use d3former_msg::{MsgError, MsgView, TensorPublisher};

use crate::codec::{send_corr, Envelope};
use crate::dag::{CORR, FEATURES, PAIRS};
use crate::node::{self, Clouds, Node};
use crate::stage_ctx::StageCtx;

/// The `match` stage: `Registrar::correspond` per pair.
pub fn run(ctx: StageCtx) -> anyhow::Result<()> {
    let registrar = ctx.registrar()?;
    node::run(ctx, Match(registrar))
}

struct Match(Registrar);

impl Node for Match {
    /// A pair announcement carries no tensors.
    type Input = ();
    type Output = Correspondences;
    const INPUT: &'static str = PAIRS;
    const JOIN: Option<&'static str> = Some(FEATURES);
    const OUTPUT: &'static str = CORR;

    fn decode(_: &MsgView<'_>) -> Result<(), MsgError> {
        Ok(())
    }

    fn process(&self, (): (), clouds: Option<Clouds<'_>>) -> anyhow::Result<Correspondences> {
        let c = node::joined(clouds)?;
        self.0.correspond(c.source, c.target)
    }

    fn send(out: &TensorPublisher, env: Envelope<'_>, c: &Correspondences) -> Result<(), MsgError> {
        send_corr(out, env, c)
    }
}
