//! The per-cloud stages: `Registrar::describe` once per cloud. `describe` (FPFH: voxel grid,
//! normals, descriptors) publishes on `features`; `backbone` (learned: voxel grid, pyramid,
//! KPConv-FPN) publishes the backbone output on `backbone` (see `codec::send_backbone`).
//! Replica `r` of `n` takes the clouds with `cloud_id % n == r`.

use d3former_msg::{MsgKind, ROLE_PAIR};

use super::codec::{decode_cloud, send_error, send_features, Envelope};
use super::dag::{BACKBONE, CLOUDS, FEATURES};
use super::stage_ctx::StageCtx;
use crate::registration::Registrar;

/// The FPFH `describe` stage.
pub fn run(ctx: StageCtx) -> anyhow::Result<()> {
    run_on(ctx, FEATURES)
}

/// The learned `backbone` stage.
pub fn run_backbone(ctx: StageCtx) -> anyhow::Result<()> {
    run_on(ctx, BACKBONE)
}

fn run_on(ctx: StageCtx, out: &str) -> anyhow::Result<()> {
    let (opts, scene) = ctx.spec.options.register_options()?;
    let registrar = Registrar::new(&opts, scene)?;
    let clouds = ctx.subscriber(CLOUDS)?;
    let features = ctx.publisher(out)?;
    ctx.ready()?;
    while ctx.wait(&[&clouds])? {
        while let Some(msg) = clouds.receive()? {
            ctx.beat();
            let header = *msg.header();
            if header.cloud_id % ctx.replicas as u64 != ctx.replica as u64 {
                continue;
            }
            let time = ctx.time(ROLE_PAIR);
            let view = match msg.view() {
                Ok(view) => view,
                Err(e) => {
                    ctx.log(format!("bad input: {e}"));
                    send_error(&features, &header, ctx.stage, Some(time), &e.to_string())?;
                    continue;
                }
            };
            if view.kind == MsgKind::Error {
                send_error(
                    &features,
                    &header,
                    ctx.stage,
                    Some(time),
                    &view.error_text(),
                )?;
                continue;
            }
            let env = Envelope {
                base: &header,
                kind: MsgKind::Data,
                sender: ctx.stage,
                time: Some(time),
            };
            match decode_cloud(&view)
                .map_err(anyhow::Error::from)
                .and_then(|c| registrar.describe(&c))
            {
                Ok(f) => send_features(&features, env, &f)?,
                Err(e) => send_error(&features, &header, ctx.stage, Some(time), &format!("{e:#}"))?,
            }
        }
    }
    Ok(())
}
