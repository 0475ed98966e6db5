//! The per-pair stages of the learned path: `fedl` and `rkdl`, both joining by id
//! ([`PairJoin`]) with the `backbone` stage's per-cloud outputs.
//!
//! - `fedl`: a pair's announcement + both clouds' backbone outputs -> `Registrar::fedl`
//!   (saliency segmentation + FEDL transformer) -> `SuperFeatures[0]` `[n_s, c]`,
//!   `SuperFeatures[1]` `[n_t, c]` on `fedl`.
//! - `rkdl`: FEDL's output + both clouds' backbone outputs (dense points, features and
//!   neighbours, straight from the backbone) -> `Registrar::rkdl` -> correspondences on
//!   `corr`.
//!
//! Both call the very functions `Registrar::correspond` chains in-process, on the same
//! tensor values, so the pipeline's `T_target_source` equals `d3former register`'s bit for bit.

use candle_core::Tensor;
use d3former_common::msg::MsgKind;

use super::codec::{decode_fedl, send_corr, send_error, send_fedl, Envelope};
use super::dag::{BACKBONE, CORR, FEDL, PAIRS};
use super::join::{receive_pairs, PairJoin};
use super::stage_ctx::StageCtx;
use crate::registration::{CloudFeatures, LearnedCloud, Registrar};

fn learned<'a>(
    s: &'a CloudFeatures,
    t: &'a CloudFeatures,
) -> anyhow::Result<(&'a LearnedCloud, &'a LearnedCloud)> {
    match (s, t) {
        (CloudFeatures::Learned(s), CloudFeatures::Learned(t)) => Ok((s, t)),
        _ => anyhow::bail!("expected backbone outputs for both clouds, got FPFH features"),
    }
}

pub fn run_fedl(ctx: StageCtx) -> anyhow::Result<()> {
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
            match learned(s, t).and_then(|(s, t)| registrar.fedl(s, t)) {
                Ok(f) => {
                    let env = Envelope {
                        base: header,
                        kind: MsgKind::Data,
                        sender: ctx.stage,
                        time: Some(time),
                    };
                    send_fedl(&out, env, &f.src_feats, &f.tgt_feats)?
                }
                Err(e) => send_error(&out, header, ctx.stage, Some(time), &format!("{e:#}"))?,
            }
            Ok(())
        })?;
    }
    Ok(())
}

/// What `rkdl` holds per pair until both clouds' backbone outputs are in: FEDL's features,
/// or the upstream error text.
type FedlFeats = Result<(Tensor, Tensor), String>;

pub fn run_rkdl(ctx: StageCtx) -> anyhow::Result<()> {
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
                let (s, t) = learned(s, t)?;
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
            match result {
                Ok(c) => send_corr(
                    &corr,
                    Envelope {
                        base: header,
                        kind: MsgKind::Data,
                        sender: ctx.stage,
                        time: Some(time),
                    },
                    &c,
                )?,
                Err(e) => send_error(&corr, header, ctx.stage, Some(time), &format!("{e:#}"))?,
            }
            Ok(())
        })?;
    }
    Ok(())
}
