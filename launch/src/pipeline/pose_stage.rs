//! The pose stage: `Registrar::estimate` per pair's correspondences.

use d3former_msg::MsgKind;

use super::codec::{decode_corr, send_error, send_result, Envelope};
use super::dag::{CORR, RESULTS};
use super::stage_ctx::StageCtx;
use crate::registration::{Method, RegisterOptions, Registrar};

pub fn run(ctx: StageCtx) -> anyhow::Result<()> {
    let (opts, scene) = ctx.spec.options.register_options()?;
    // The estimator does not depend on the front end: no model to load here.
    let opts = RegisterOptions {
        method: Method::Fpfh,
        ..opts
    };
    let registrar = Registrar::new(&opts, scene)?;
    let corr = ctx.subscriber(CORR)?;
    let results = ctx.publisher(RESULTS)?;
    ctx.ready()?;
    while ctx.wait(&[&corr])? {
        while let Some(msg) = corr.receive()? {
            let header = *msg.header();
            let time = ctx.pair_time();
            let view = match msg.view() {
                Ok(view) => view,
                Err(e) => {
                    ctx.log(format!("bad input: {e}"));
                    send_error(&results, &header, ctx.stage, Some(time), &e.to_string())?;
                    continue;
                }
            };
            if view.kind == MsgKind::Error {
                send_error(&results, &header, ctx.stage, Some(time), &view.error_text())?;
                continue;
            }
            let env = Envelope {
                base: &header,
                kind: MsgKind::Data,
                sender: ctx.stage,
                time: Some(time),
            };
            match decode_corr(&view)
                .map_err(anyhow::Error::from)
                .and_then(|c| registrar.estimate(&c))
            {
                Ok(r) => send_result(&results, env, &r)?,
                Err(e) => send_error(&results, &header, ctx.stage, Some(time), &format!("{e:#}"))?,
            }
        }
    }
    Ok(())
}
