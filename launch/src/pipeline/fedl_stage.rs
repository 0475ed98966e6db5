//! The `fedl` stage: a pair's announcement + both clouds' backbone outputs ->
//! `Registrar::fedl` (saliency segmentation + FEDL transformer) -> `SuperFeatures[0]`
//! `[n_s, c]`, `SuperFeatures[1]` `[n_t, c]` on `fedl`. It calls the function
//! `Registrar::correspond` chains in-process, on the same tensor values, so the pipeline's
//! `T_target_source` equals `d3former register`'s bit for bit.

use super::codec::send_fedl;
use super::dag::{BACKBONE, FEDL, PAIRS};
use super::pair_join::{learned_clouds, receive_pairs, send_or_error, PairJoin};
use super::stage_ctx::StageCtx;
use crate::registration::Registrar;

pub fn run(ctx: StageCtx) -> anyhow::Result<()> {
    let (opts, scene) = ctx.spec.options.register_options()?;
    let registrar = Registrar::new(&opts, scene)?;
    let pairs = ctx.subscriber(PAIRS)?;
    let backbone = ctx.subscriber(BACKBONE)?;
    let out = ctx.publisher(FEDL)?;
    ctx.ready()?;
    let mut join = PairJoin::<()>::new(&ctx, true);
    while ctx.wait(&[&pairs, &backbone])? {
        receive_pairs(&ctx, &pairs, &out, &mut join)?;
        join.receive_clouds(&ctx, &backbone)?;
        join.run_ready(&ctx, &out, |header, (), s, t, time| {
            let result = learned_clouds(s, t).and_then(|(s, t)| registrar.fedl(s, t));
            send_or_error(&ctx, &out, header, time, result, |out, env, f| {
                send_fedl(out, env, &f.src_feats, &f.tgt_feats)
            })
        })?;
    }
    Ok(())
}
