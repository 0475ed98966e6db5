//! The `fedl` stage: a pair's announcement + both clouds' backbone outputs ->
//! `FedlStage::run` (saliency segmentation + FEDL transformer; the process holds FEDL's
//! weights only) -> `SuperFeatures[0]`
//! `[n_s, c]`, `SuperFeatures[1]` `[n_t, c]` on `fedl`. It calls the function
//! `Registrar::correspond` chains in-process, on the same tensor values, so the pipeline's
//! `T_target_source` equals `d3former register`'s bit for bit.

use d3former_model::FedlOutput;
use d3former_model::FedlStage;
use d3former_msg::{MsgError, MsgView, TensorPublisher};

use crate::codec::{send_fedl, Envelope};
use crate::dag::{BACKBONE, FEDL, PAIRS};
use crate::node::{self, Clouds, Node};
use crate::pair_join::learned_clouds;
use crate::stage_ctx::StageCtx;

pub fn run(ctx: StageCtx) -> anyhow::Result<()> {
    let (opts, scene) = ctx.spec.register_options()?;
    let fedl = FedlStage::load(&opts, scene)?;
    node::run(ctx, Fedl(fedl))
}

struct Fedl(FedlStage);

impl Node for Fedl {
    /// A pair announcement carries no tensors.
    type Input = ();
    type Output = FedlOutput;
    const INPUT: &'static str = PAIRS;
    const JOIN: Option<&'static str> = Some(BACKBONE);
    const OUTPUT: &'static str = FEDL;

    fn decode(_: &MsgView<'_>) -> Result<(), MsgError> {
        Ok(())
    }

    fn process(&self, (): (), clouds: Option<Clouds<'_>>) -> anyhow::Result<FedlOutput> {
        let c = node::joined(clouds)?;
        let (s, t) = learned_clouds(c.source, c.target)?;
        self.0.run(s, t)
    }

    fn send(out: &TensorPublisher, env: Envelope<'_>, f: &FedlOutput) -> Result<(), MsgError> {
        send_fedl(out, env, &f.src_feats, &f.tgt_feats)
    }
}
