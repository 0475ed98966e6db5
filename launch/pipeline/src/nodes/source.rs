//! The source stage: reads the plan's clouds and publishes, per pair, an announcement on
//! `pairs` and each cloud the first time a pair needs it on `clouds` (with how many pending
//! pairs will use it). Lossless mode keeps at most `window` pairs in flight and learns from
//! the sink's `done` which finished; on `Resend` (supervisor, after a restart) it sends every
//! unfinished in-flight pair again, and every later pair sends its clouds again too (the
//! restarted stage may have held them). A restarted source skips pairs already in
//! results.jsonl.

use std::collections::{BTreeSet, HashSet};

use d3former_common::PointCloud;
use d3former_msg::{MsgHeader, MsgKind, StageId, ROLE_PAIR};

use crate::cloud_loader::CloudLoader;
use crate::codec::{send_cloud, send_empty, send_error, Envelope};
use crate::dag::{CLOUDS, CONTROL, DONE, PAIRS};
use crate::results::finished_pairs;
use crate::spec::Mode;
use crate::stage_ctx::StageCtx;

pub fn run(ctx: StageCtx) -> anyhow::Result<()> {
    let plan = ctx.spec.plan.clone();
    let clouds = ctx.publisher(CLOUDS)?;
    let pairs = ctx.publisher(PAIRS)?;
    let done_sub = ctx.subscriber(DONE)?;
    let control = ctx.subscriber(CONTROL)?;
    ctx.ready()?;
    let mut loader = CloudLoader::new(&plan);
    let mut done = vec![false; plan.pairs.len()];
    for p in finished_pairs(&ctx.spec.results_path) {
        if let Some(d) = done.get_mut(p as usize) {
            *d = true;
        }
    }
    let live = ctx.spec.mode == Mode::Live;
    let window = ctx.spec.window.max(1);
    let mut cloud_sent = vec![false; plan.clouds.len()];
    let mut in_flight: BTreeSet<usize> = BTreeSet::new();
    let mut next = 0usize;
    let mut frame = 0u64;
    let mut send_pair = |p: usize,
                         resend: &mut Option<HashSet<usize>>,
                         done: &[bool],
                         cloud_sent: &mut [bool]|
     -> anyhow::Result<()> {
        let pair = &plan.pairs[p];
        frame += 1;
        let base = MsgHeader {
            frame_id: frame,
            pair_id: p as u64,
            target_cloud_id: pair.target as u64,
            source_cloud_id: pair.source as u64,
            ..Default::default()
        };
        let time = ctx.time(ROLE_PAIR);
        send_empty(
            &pairs,
            Envelope {
                base: &base,
                kind: MsgKind::Data,
                sender: StageId::Source,
                time: Some(time),
            },
        )?;
        for c in [pair.target, pair.source] {
            let again = resend.as_mut().is_some_and(|set| set.insert(c));
            if cloud_sent[c] && !again {
                continue;
            }
            cloud_sent[c] = true;
            frame += 1;
            let uses = plan.uses(c, |i| !done[i]);
            let base = MsgHeader {
                frame_id: frame,
                cloud_id: c as u64,
                uses,
                ..Default::default()
            };
            let time = ctx.time(ROLE_PAIR);
            match loader.load_counted(c) {
                Ok((cloud, dropped)) => {
                    if dropped > 0 {
                        ctx.log(format!(
                            "{}: dropped {dropped} NaN / infinite points",
                            plan.clouds[c].name
                        ));
                    }
                    send_cloud_msg(&clouds, &base, time, &cloud)?
                }
                Err(e) => send_error(
                    &clouds,
                    &base,
                    StageId::Source,
                    Some(time),
                    &format!("{e:#}"),
                )?,
            }
        }
        Ok(())
    };
    // Pacing: pair k is announced no earlier than k / rate_hz after the first.
    let paced_from = std::time::Instant::now();
    let due = |k: usize| {
        ctx.spec
            .rate_hz
            .map(|r| paced_from + std::time::Duration::from_secs_f64(k as f64 / r))
    };
    loop {
        while next < plan.pairs.len() && (live || in_flight.len() < window) {
            if let Some(at) = due(next) {
                let now = std::time::Instant::now();
                if at > now {
                    // Short (at most one period): the inputs are drained after the send.
                    std::thread::sleep(at - now);
                }
            }
            // A live burst never waits for input: beat per pair so the watchdog sees work,
            // and take the sink's `done`s (a full `done` channel would block the sink).
            ctx.beat();
            drain_done(&done_sub, &mut done, &mut in_flight)?;
            if !done[next] {
                send_pair(next, &mut None, &done, &mut cloud_sent)?;
                // Live: a stale pair is not re-sent after a restart (latest wins), so only
                // lossless runs track what is in flight (and memory stays flat).
                if !live {
                    in_flight.insert(next);
                }
            }
            next += 1;
        }
        if !live && done.iter().all(|d| *d) {
            return Ok(());
        }
        if !ctx.wait(&[&done_sub, &control])? {
            return Ok(());
        }
        drain_done(&done_sub, &mut done, &mut in_flight)?;
        let mut resend = false;
        while let Some(msg) = control.receive()? {
            resend |= msg.header().kind == MsgKind::Resend as u32;
        }
        if resend {
            let todo: Vec<usize> = in_flight.iter().copied().filter(|p| !done[*p]).collect();
            ctx.log(format!("resending {} unfinished pairs", todo.len()));
            // A restarted stage lost every cloud it held (the join stage caches clouds for
            // later pairs): pairs sent from now on send their clouds again.
            cloud_sent.fill(false);
            let mut round = Some(HashSet::new());
            for p in todo {
                send_pair(p, &mut round, &done, &mut cloud_sent)?;
            }
        }
    }
}

/// Takes every `done` the sink sent: those pairs are finished and no longer in flight.
fn drain_done(
    done_sub: &d3former_msg::TensorSubscriber,
    done: &mut [bool],
    in_flight: &mut BTreeSet<usize>,
) -> anyhow::Result<()> {
    while let Some(msg) = done_sub.receive()? {
        let h = msg.header();
        if h.kind == MsgKind::Done as u32 {
            if let Some(d) = done.get_mut(h.pair_id as usize) {
                *d = true;
            }
            in_flight.remove(&(h.pair_id as usize));
        }
    }
    Ok(())
}

fn send_cloud_msg(
    publisher: &d3former_msg::TensorPublisher,
    base: &MsgHeader,
    time: d3former_msg::StageTime,
    cloud: &PointCloud,
) -> anyhow::Result<()> {
    let env = Envelope {
        base,
        kind: MsgKind::Data,
        sender: StageId::Source,
        time: Some(time),
    };
    Ok(send_cloud(publisher, env, cloud)?)
}
