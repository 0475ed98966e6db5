//! The `rkdl` stage: FEDL's output (the pair message) + both clouds' backbone outputs
//! (dense points, features and neighbours, straight from the backbone) ->
//! `RkdlStage::run` -> correspondences on `corr`; bit for bit `d3former register`'s. The
//! process holds RKDL's weights only.

use candle_core::Tensor;
use d3former_common::Correspondences;
use d3former_model::RkdlStage;
use d3former_msg::{MsgError, MsgView, TensorPublisher};

use crate::codec::{decode_fedl, send_corr, Envelope};
use crate::dag::{BACKBONE, CORR, FEDL};
use crate::node::{self, Clouds, Node};
use crate::pair_join::learned_clouds;
use crate::stage_ctx::StageCtx;

pub fn run(ctx: StageCtx) -> anyhow::Result<()> {
    let (opts, scene) = ctx.spec.register_options()?;
    let rkdl = RkdlStage::load(&opts, scene)?;
    node::run(ctx, Rkdl(rkdl))
}

struct Rkdl(RkdlStage);

impl Node for Rkdl {
    /// FEDL's superpoint features of source and target.
    type Input = (Tensor, Tensor);
    type Output = Correspondences;
    const INPUT: &'static str = FEDL;
    const JOIN: Option<&'static str> = Some(BACKBONE);
    const OUTPUT: &'static str = CORR;
    /// FEDL's message carries both clouds' trails already.
    const MERGE_TRAILS: bool = false;

    fn decode(view: &MsgView<'_>) -> Result<(Tensor, Tensor), MsgError> {
        decode_fedl(view)
    }

    fn process(
        &self,
        (fs, ft): (Tensor, Tensor),
        clouds: Option<Clouds<'_>>,
    ) -> anyhow::Result<Correspondences> {
        let c = node::joined(clouds)?;
        let (s, t) = learned_clouds(c.source, c.target)?;
        let (ns, nt) = (fs.dim(0)?, ft.dim(0)?);
        if ns != s.backbone.superpoints.len() || nt != t.backbone.superpoints.len() {
            anyhow::bail!(
                "FEDL features for {ns} / {nt} superpoints, the backbone gave {} / {}",
                s.backbone.superpoints.len(),
                t.backbone.superpoints.len()
            );
        }
        Ok(self.0.run((&fs, &ft), s, t)?.correspondences)
    }

    fn send(out: &TensorPublisher, env: Envelope<'_>, c: &Correspondences) -> Result<(), MsgError> {
        send_corr(out, env, c)
    }
}
