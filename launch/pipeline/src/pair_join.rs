//! Joining per-cloud outputs with per-pair messages by id: what the `match`, `fedl` and
//! `rkdl` stages are built on.
//!
//! [`PairJoin`] holds a pair until its message and both clouds' per-cloud outputs are in,
//! then hands all three to the stage. A cloud's output stays cached until every pair that
//! uses it (the count the source put in `uses`) has been handled, so in stream mode each
//! cloud is described once and used for both of its pairs. Three stages use it:
//!
//! - `match` (FPFH): `pairs` + `features` -> `Registrar::correspond` -> `corr`;
//! - `fedl` (learned): `pairs` + `backbone` -> `Registrar::fedl` -> `fedl`;
//! - `rkdl` (learned): `fedl` (the pair message, carrying FEDL's features) + `backbone`
//!   (the dense half, straight from the backbone) -> `Registrar::rkdl` -> `corr`.
//!
//! Replicas: replica `r` of `n` handles the pairs with `pair_id % n == r`. Every replica
//! sees every cloud's output; it keeps a cloud only while one of its own pairs that is not
//! yet handled (here, or finished before this process started) uses it, so the source's
//! `uses` count (over all pairs) is not needed then.

use std::collections::{BTreeMap, HashMap, HashSet};

use d3former_msg::{
    MsgError, MsgHeader, MsgKind, StageTime, TensorPublisher, TensorSubscriber, ROLE_SOURCE,
    ROLE_TARGET,
};

use super::codec::{decode_features, send_error, Envelope};
use super::results::finished_pairs;
use super::stage_ctx::{ids, StageCtx};
use d3former_model::{CloudFeatures, LearnedCloud};

struct Cloud {
    features: Result<CloudFeatures, String>,
    header: MsgHeader,
    uses_left: u32,
}

/// The pairs and per-cloud outputs one joining stage holds; `P` is what a pair message
/// carries besides its ids (nothing for `match` and `fedl`, FEDL's output for `rkdl`).
pub struct PairJoin<P> {
    clouds: HashMap<u64, Cloud>,
    pending: BTreeMap<u64, (MsgHeader, P)>,
    replica: u64,
    replicas: u64,
    /// Replicated: which of my pairs use each cloud.
    my_pairs_of: HashMap<u64, Vec<u64>>,
    handled: HashSet<u64>,
    /// Append both clouds' timing trails to the pair's (not when the pair message already
    /// carries them, as FEDL's output does).
    merge_trails: bool,
    /// Live mode: at most this many clouds and waiting pairs are kept, the oldest (lowest
    /// id: ids grow with the stream) evicted first. A live channel drops messages, so a cloud
    /// whose pairs were dropped would otherwise wait for ever, and so would a pair whose
    /// cloud was dropped (the sink records it as dropped).
    live_cap: Option<usize>,
}

/// Live mode's cap on a join's clouds and pairs: a few channel buffers' worth.
fn live_cap(ctx: &StageCtx) -> Option<usize> {
    (ctx.spec.mode == super::spec::Mode::Live).then(|| 4 * ctx.spec.qos.buffer.max(1) + 4)
}

impl<P> PairJoin<P> {
    pub fn new(ctx: &StageCtx, merge_trails: bool) -> Self {
        let (replica, replicas) = (ctx.replica as u64, ctx.replicas as u64);
        let mut my_pairs_of: HashMap<u64, Vec<u64>> = HashMap::new();
        if replicas > 1 {
            for (i, p) in ctx
                .spec
                .plan
                .pairs
                .iter()
                .enumerate()
                .filter(|(i, _)| *i as u64 % replicas == replica)
            {
                for c in [p.target, p.source] {
                    my_pairs_of.entry(c as u64).or_default().push(i as u64);
                }
            }
        }
        PairJoin {
            clouds: HashMap::new(),
            pending: BTreeMap::new(),
            replica,
            replicas,
            my_pairs_of,
            handled: finished_pairs(&ctx.spec.results_path).into_iter().collect(),
            merge_trails,
            live_cap: live_cap(ctx),
        }
    }

    /// Live mode: drops the oldest clouds and pairs beyond the cap.
    fn evict_stale(&mut self) {
        let Some(cap) = self.live_cap else {
            return;
        };
        while self.pending.len() > cap {
            self.pending.pop_first();
        }
        while self.clouds.len() > cap {
            let Some(&oldest) = self.clouds.keys().min() else {
                break;
            };
            self.clouds.remove(&oldest);
        }
    }

    /// Whether this replica handles the item keyed `id` (a pair id, or a cloud id for
    /// per-cloud nodes): replica `r` of `n` takes the ids that are `r` modulo `n`.
    pub fn mine(&self, id: u64) -> bool {
        id % self.replicas == self.replica
    }

    /// A pair message (the first one of a pair id wins until the pair is handled).
    pub fn add_pair(&mut self, header: MsgHeader, payload: P) {
        self.pending
            .entry(header.pair_id)
            .or_insert((header, payload));
        self.evict_stale();
    }

    /// Takes every per-cloud message waiting on `sub` (FPFH features or backbone outputs;
    /// a bad or error message is kept as that cloud's error).
    pub fn receive_clouds(&mut self, ctx: &StageCtx, sub: &TensorSubscriber) -> anyhow::Result<()> {
        while let Some(msg) = sub.receive()? {
            let header = *msg.header();
            if self.replicas > 1 && !self.my_pairs_of.contains_key(&header.cloud_id) {
                continue;
            }
            let result = match msg.view() {
                Ok(view) if view.kind == MsgKind::Error => Err(view.error_text()),
                Ok(view) => decode_features(&view).map_err(|e| e.to_string()),
                Err(e) => Err(e.to_string()),
            };
            if let Err(e) = &result {
                ctx.log(format!("{}: {e}", ids(&header)));
            }
            self.clouds.insert(
                header.cloud_id,
                Cloud {
                    features: result,
                    header,
                    uses_left: header.uses.max(1),
                },
            );
        }
        self.evict_stale();
        Ok(())
    }

    /// Runs `f(pair header, payload, source, target, timing)` for every pair whose clouds are
    /// both in; a failed cloud becomes an error record on `out` instead. `f` sends its own
    /// output (or error record) for the pair.
    pub fn run_ready(
        &mut self,
        ctx: &StageCtx,
        out: &TensorPublisher,
        mut f: impl FnMut(
            &MsgHeader,
            P,
            &CloudFeatures,
            &CloudFeatures,
            StageTime,
        ) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        let ready: Vec<u64> = self
            .pending
            .iter()
            .filter(|(_, (h, _))| {
                self.clouds.contains_key(&h.target_cloud_id)
                    && self.clouds.contains_key(&h.source_cloud_id)
            })
            .map(|(id, _)| *id)
            .collect();
        for pair_id in ready {
            let Some((pair, payload)) = self.pending.remove(&pair_id) else {
                continue;
            };
            ctx.beat();
            let time = ctx.pair_time();
            let (tgt, src) = (
                &self.clouds[&pair.target_cloud_id],
                &self.clouds[&pair.source_cloud_id],
            );
            let mut header = pair;
            if self.merge_trails {
                merge_trail(&mut header, &tgt.header, ROLE_TARGET);
                merge_trail(&mut header, &src.header, ROLE_SOURCE);
            }
            match (&src.features, &tgt.features) {
                (Ok(s), Ok(t)) => f(&header, payload, s, t, time)?,
                (Err(e), _) => send_error(
                    out,
                    &header,
                    ctx.stage,
                    Some(time),
                    &format!("source cloud: {e}"),
                )?,
                (_, Err(e)) => send_error(
                    out,
                    &header,
                    ctx.stage,
                    Some(time),
                    &format!("target cloud: {e}"),
                )?,
            }
            self.handled.insert(pair_id);
            for cloud in [pair.target_cloud_id, pair.source_cloud_id] {
                if self.replicas > 1 {
                    let all_handled = self
                        .my_pairs_of
                        .get(&cloud)
                        .is_none_or(|ps| ps.iter().all(|p| self.handled.contains(p)));
                    if all_handled {
                        self.clouds.remove(&cloud);
                    }
                } else if let Some(c) = self.clouds.get_mut(&cloud) {
                    c.uses_left = c.uses_left.saturating_sub(1);
                    if c.uses_left == 0 {
                        self.clouds.remove(&cloud);
                    }
                }
            }
        }
        Ok(())
    }
}

/// Appends a cloud's timing trail to a pair's, tagged with the cloud's role in the pair.
fn merge_trail(pair: &mut MsgHeader, cloud: &MsgHeader, role: u16) {
    for t in cloud.times() {
        pair.push_time(StageTime { role, ..*t });
    }
}

/// Both clouds' backbone outputs, or why not.
pub fn learned_clouds<'a>(
    s: &'a CloudFeatures,
    t: &'a CloudFeatures,
) -> anyhow::Result<(&'a LearnedCloud, &'a LearnedCloud)> {
    match (s, t) {
        (CloudFeatures::Learned(s), CloudFeatures::Learned(t)) => Ok((s, t)),
        _ => anyhow::bail!("expected backbone outputs for both clouds, got FPFH features"),
    }
}

/// A pair's result on `out` by `send`, or its error record (the error with its causes).
pub fn send_or_error<T>(
    ctx: &StageCtx,
    out: &TensorPublisher,
    header: &MsgHeader,
    time: StageTime,
    result: anyhow::Result<T>,
    send: impl FnOnce(&TensorPublisher, Envelope<'_>, &T) -> Result<(), MsgError>,
) -> anyhow::Result<()> {
    match result {
        Ok(v) => {
            let env = Envelope {
                base: header,
                kind: MsgKind::Data,
                sender: ctx.stage,
                time: Some(time),
            };
            send(out, env, &v)?
        }
        Err(e) => send_error(out, header, ctx.stage, Some(time), &format!("{e:#}"))?,
    }
    Ok(())
}
