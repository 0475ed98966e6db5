//! The per-pair join stage: waits until a pair's announcement and both clouds' features are
//! in, then runs `Registrar::correspond`. A cloud's features stay cached until every pair
//! that uses it (the count the source put in `uses`) has been matched, so in stream mode
//! each cloud is described once and used for both of its pairs.
//!
//! Replicas: replica `r` of `n` matches the pairs with `pair_id % n == r`. Every replica
//! sees every cloud's features; it keeps a cloud only while one of its own pairs that is not
//! yet matched (here, or finished before this process started) uses it, so the source's
//! `uses` count (over all pairs) is not needed then.

use std::collections::{BTreeMap, HashMap, HashSet};

use d3former_common::msg::{MsgHeader, MsgKind, StageTime, ROLE_SOURCE, ROLE_TARGET};

use super::codec::{decode_features, send_corr, send_error, Envelope};
use super::dag::{CORR, FEATURES, PAIRS};
use super::results::finished_pairs;
use super::stage_ctx::{ids, StageCtx};
use crate::registration::{CloudFeatures, Registrar};

struct Cloud {
    features: Result<CloudFeatures, String>,
    header: MsgHeader,
    uses_left: u32,
}

pub fn run(ctx: StageCtx) -> anyhow::Result<()> {
    let (opts, scene) = ctx.spec.options.register_options()?;
    let registrar = Registrar::new(&opts, scene)?;
    let pairs = ctx.subscriber(PAIRS)?;
    let features = ctx.subscriber(FEATURES)?;
    let corr = ctx.publisher(CORR)?;
    ctx.ready()?;
    let mut clouds: HashMap<u64, Cloud> = HashMap::new();
    let mut pending: BTreeMap<u64, MsgHeader> = BTreeMap::new();
    let (replica, replicas) = (ctx.replica as u64, ctx.replicas as u64);
    let plan = &ctx.spec.plan;
    let mine = |pair: u64| pair % replicas == replica;
    // Replicated: which of my pairs use each cloud, and which of them are matched.
    let mut my_pairs_of: HashMap<u64, Vec<u64>> = HashMap::new();
    if replicas > 1 {
        for (i, p) in plan.pairs.iter().enumerate().filter(|(i, _)| mine(*i as u64)) {
            for c in [p.target, p.source] {
                my_pairs_of.entry(c as u64).or_default().push(i as u64);
            }
        }
    }
    let mut matched: HashSet<u64> = finished_pairs(&ctx.spec.results_path).into_iter().collect();
    while ctx.wait(&[&pairs, &features])? {
        while let Some(msg) = pairs.receive()? {
            let header = *msg.header();
            if !mine(header.pair_id) {
                continue;
            }
            match msg.view() {
                Ok(_) => {
                    pending.entry(header.pair_id).or_insert(header);
                }
                Err(e) => send_error(&corr, &header, ctx.stage, Some(ctx.pair_time()), &e.to_string())?,
            }
        }
        while let Some(msg) = features.receive()? {
            let header = *msg.header();
            let result = match msg.view() {
                Ok(view) if view.kind == MsgKind::Error => Err(view.error_text()),
                Ok(view) => decode_features(&view).map_err(|e| e.to_string()),
                Err(e) => Err(e.to_string()),
            };
            if replicas > 1 && !my_pairs_of.contains_key(&header.cloud_id) {
                continue;
            }
            if let Err(e) = &result {
                ctx.log(format!("{}: {e}", ids(&header)));
            }
            clouds.insert(header.cloud_id, Cloud { features: result, header, uses_left: header.uses.max(1) });
        }
        let ready: Vec<u64> = pending
            .iter()
            .filter(|(_, h)| clouds.contains_key(&h.target_cloud_id) && clouds.contains_key(&h.source_cloud_id))
            .map(|(id, _)| *id)
            .collect();
        for pair_id in ready {
            let Some(pair) = pending.remove(&pair_id) else { continue };
            let time = ctx.pair_time();
            let (tgt, src) = (&clouds[&pair.target_cloud_id], &clouds[&pair.source_cloud_id]);
            let mut header = pair;
            merge_trail(&mut header, &tgt.header, ROLE_TARGET);
            merge_trail(&mut header, &src.header, ROLE_SOURCE);
            match (&src.features, &tgt.features) {
                (Ok(s), Ok(t)) => {
                    match registrar.correspond(s, t) {
                        Ok(c) => send_corr(&corr, Envelope { base: &header, kind: MsgKind::Data, sender: ctx.stage, time: Some(time) }, &c)?,
                        Err(e) => send_error(&corr, &header, ctx.stage, Some(time), &format!("{e:#}"))?,
                    }
                }
                (Err(e), _) => send_error(&corr, &header, ctx.stage, Some(time), &format!("source cloud: {e}"))?,
                (_, Err(e)) => send_error(&corr, &header, ctx.stage, Some(time), &format!("target cloud: {e}"))?,
            }
            matched.insert(pair_id);
            for cloud in [pair.target_cloud_id, pair.source_cloud_id] {
                if replicas > 1 {
                    let all_matched = my_pairs_of.get(&cloud).is_none_or(|ps| ps.iter().all(|p| matched.contains(p)));
                    if all_matched {
                        clouds.remove(&cloud);
                    }
                } else if let Some(c) = clouds.get_mut(&cloud) {
                    c.uses_left = c.uses_left.saturating_sub(1);
                    if c.uses_left == 0 {
                        clouds.remove(&cloud);
                    }
                }
            }
        }
    }
    Ok(())
}

/// Appends a cloud's timing trail to a pair's, tagged with the cloud's role in the pair.
fn merge_trail(pair: &mut MsgHeader, cloud: &MsgHeader, role: u16) {
    for t in cloud.times() {
        pair.push_time(StageTime { role, ..*t });
    }
}
