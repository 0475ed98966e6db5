//! The `rkdl` stage: FEDL's output (the pair message) + both clouds' backbone outputs
//! (dense points, features and neighbours, straight from the backbone) ->
//! `Registrar::rkdl` -> correspondences on `corr`; bit for bit `d3former register`'s.

use candle_core::Tensor;
use d3former_msg::MsgKind;

use super::codec::{decode_fedl, send_corr, send_error};
use super::dag::{BACKBONE, CORR, FEDL};
use super::pair_join::{learned_clouds, send_or_error, PairJoin};
use super::stage_ctx::StageCtx;
use crate::registration::Registrar;

/// What `rkdl` holds per pair until both clouds' backbone outputs are in: FEDL's features,
/// or the upstream error text.
type FedlFeats = Result<(Tensor, Tensor), String>;

pub fn run(ctx: StageCtx) -> anyhow::Result<()> {
    let (opts, scene) = ctx.spec.options.register_options()?;
    let registrar = Registrar::new(&opts, scene)?;
    let fedl = ctx.subscriber(FEDL)?;
    let backbone = ctx.subscriber(BACKBONE)?;
    let corr = ctx.publisher(CORR)?;
    ctx.ready()?;
    let mut join = PairJoin::<FedlFeats>::new(&ctx, false);
    while ctx.wait(&[&fedl, &backbone])? {
        while let Some(msg) = fedl.receive()? {
            let header = *msg.header();
            if !join.mine(header.pair_id) {
                continue;
            }
            match msg.view() {
                Ok(view) if view.kind == MsgKind::Error => {
                    join.add_pair(header, Err(view.error_text()))
                }
                Ok(view) => join.add_pair(header, decode_fedl(&view).map_err(|e| e.to_string())),
                // Ids that cannot be trusted: an error record now, nothing waits for them.
                Err(e) => {
                    ctx.log(format!("bad input: {e}"));
                    send_error(
                        &corr,
                        &header,
                        ctx.stage,
                        Some(ctx.pair_time()),
                        &e.to_string(),
                    )?
                }
            }
        }
        join.receive_clouds(&ctx, &backbone)?;
        join.run_ready(&ctx, &corr, |header, feats, s, t, time| {
            let result = feats.map_err(anyhow::Error::msg).and_then(|(fs, ft)| {
                let (s, t) = learned_clouds(s, t)?;
                let (ns, nt) = (fs.dim(0)?, ft.dim(0)?);
                if ns != s.backbone.superpoints.len() || nt != t.backbone.superpoints.len() {
                    anyhow::bail!(
                        "FEDL features for {ns} / {nt} superpoints, the backbone gave {} / {}",
                        s.backbone.superpoints.len(),
                        t.backbone.superpoints.len()
                    );
                }
                Ok(registrar.rkdl(&fs, &ft, s, t)?.correspondences)
            });
            send_or_error(&ctx, &corr, header, time, result, send_corr)
        })?;
    }
    Ok(())
}
