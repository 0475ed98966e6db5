//! The `match` stage (FPFH): a pair's announcement + both clouds' FPFH features ->
//! `Registrar::correspond` -> correspondences on `corr`.

use super::codec::send_corr;
use super::dag::{CORR, FEATURES, PAIRS};
use super::pair_join::{receive_pairs, send_or_error, PairJoin};
use super::stage_ctx::StageCtx;
use crate::registration::Registrar;

/// The `match` stage: `Registrar::correspond` per pair.
pub fn run(ctx: StageCtx) -> anyhow::Result<()> {
    let (opts, scene) = ctx.spec.options.register_options()?;
    let registrar = Registrar::new(&opts, scene)?;
    let pairs = ctx.subscriber(PAIRS)?;
    let features = ctx.subscriber(FEATURES)?;
    let corr = ctx.publisher(CORR)?;
    ctx.ready()?;
    let mut join = PairJoin::<()>::new(&ctx, true);
    while ctx.wait(&[&pairs, &features])? {
        receive_pairs(&ctx, &pairs, &corr, &mut join)?;
        join.receive_clouds(&ctx, &features)?;
        join.run_ready(&ctx, &corr, |header, (), s, t, time| {
            send_or_error(
                &ctx,
                &corr,
                header,
                time,
                registrar.correspond(s, t),
                send_corr,
            )
        })?;
    }
    Ok(())
}
