//! Links between hosts: a channel whose producers and consumers run on different hosts is
//! carried over Zenoh, one key per producing host, while every link within a host stays
//! iceoryx2 shared memory.
//!
//! On the producing host a *link-out* thread subscribes to the local channel like any
//! consumer and puts each message as a frame ([`d3former_msg::encode_frame`]: the
//! same header, tensor table and ids) on `d3former/run/<pipeline>/ch/<channel>/<host>`. On a
//! consuming host a *link-in* thread subscribes to that key and publishes each frame into
//! its local channel, where the consumer validates it like a local message (a malformed one
//! becomes its usual error record). Link-ins publish with their own iceoryx2 publishers, and
//! the link-outs of the same host skip what those publishers sent, so nothing goes back.
//!
//! Modes: `lossless` puts with congestion control `Block` and receives into a bounded FIFO,
//! so a slow consumer blocks its link-in, the FIFO fills, Zenoh stops reading the TCP
//! link, and the producer's put blocks: back-pressure with a bounded queue on both sides.
//! `live` puts with `Drop` and receives into a ring that keeps only the newest frames:
//! stale frames are dropped at the link, latest wins.

use std::collections::HashSet;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::Duration;

use anyhow::Context;
use d3former_msg::{now_ns, Inbox, IpcNode, MsgError, StageId, StageTime, LINK_CHANNELS};
use serde::{Deserialize, Serialize};
use zenoh::handlers::{FifoChannel, RingChannel};
use zenoh::qos::CongestionControl;
use zenoh::Wait;

use super::dag::qos_for;
use super::spec::RunSpec;
use super::stage_ctx::POLL;

/// Zenoh endpoints of one process (`tcp/ADDR:PORT`).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Endpoints {
    /// Where this process accepts Zenoh sessions.
    pub listen: Vec<String>,
    /// Where it opens sessions to (retried until they answer).
    pub connect: Vec<String>,
}

/// Opens a Zenoh peer session. With endpoints given, multicast scouting is off: only the
/// named links are used, which is what a test's network namespaces (and most deployments
/// behind firewalls) need; with none, peers find each other by multicast scouting.
pub fn open_session(endpoints: &Endpoints) -> anyhow::Result<zenoh::Session> {
    let mut config = zenoh::Config::default();
    let set = |config: &mut zenoh::Config, key: &str, value: String| {
        config
            .insert_json5(key, &value)
            .map_err(|e| anyhow::anyhow!("zenoh config {key} = {value}: {e}"))
    };
    set(&mut config, "mode", "\"peer\"".into())?;
    if !endpoints.listen.is_empty() || !endpoints.connect.is_empty() {
        set(&mut config, "scouting/multicast/enabled", "false".into())?;
    }
    set(
        &mut config,
        "listen/endpoints",
        serde_json::to_string(&endpoints.listen)?,
    )?;
    set(
        &mut config,
        "connect/endpoints",
        serde_json::to_string(&endpoints.connect)?,
    )?;
    // Keep retrying a connect endpoint that does not answer yet (a node started before its
    // peer, or a link that went down): every second, for ever.
    set(&mut config, "connect/timeout_ms", "-1".into())?;
    set(&mut config, "connect/exit_on_failure", "false".into())?;
    set(
        &mut config,
        "connect/retry",
        "{period_init_ms: 200, period_max_ms: 1000, period_increase_factor: 2}".into(),
    )?;
    set(&mut config, "listen/timeout_ms", "0".into())?;
    // A full send queue (a slow consumer, or a link that is down for a moment) is
    // back-pressure: block the put for up to 15 s rather than close the session after
    // Zenoh's default 5 s. Past that the session closes, the peers' tokens go, and the
    // launcher and the node treat it as a lost node (see `remote`).
    set(
        &mut config,
        "transport/link/tx/queue/congestion_control/block/wait_before_close",
        "15000000".into(),
    )?;
    zenoh::open(config)
        .wait()
        .map_err(|e| anyhow::anyhow!("open the Zenoh session ({endpoints:?}): {e}"))
}

/// The key a host puts a channel's messages on.
pub fn channel_key(pipeline_id: &str, channel: &str, from_host: &str) -> String {
    format!("d3former/run/{pipeline_id}/ch/{channel}/{from_host}")
}

/// One end of a link on this host.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum LinkEnd {
    /// Local messages of `channel` go out to the hosts that consume it.
    Out { channel: String },
    /// Messages of `channel` from host `from` come in.
    In { channel: String, from: String },
}

/// Frames and bytes that crossed one link end, and latency as this host's clock sees it.
#[derive(Debug, Default)]
pub struct LinkCounters {
    pub frames: AtomicU64,
    pub bytes: AtomicU64,
    /// Frames whose framing was broken (dropped, logged).
    pub malformed: AtomicU64,
    /// Link-in only: sum of (arrival - the producer's publish time) over frames, ns, with
    /// the producer's clock corrected by the measured offset.
    pub latency_ns_sum: AtomicU64,
}

/// One running link end and what went through it.
#[derive(Clone)]
pub struct LinkStat {
    pub end: LinkEnd,
    pub counters: Arc<LinkCounters>,
}

/// What one link end of a host carried in a run (the launcher prints these and labels the
/// trace's link tracks with them).
#[derive(Clone, Debug, PartialEq)]
pub struct LinkReport {
    pub channel: String,
    /// `fedl in from b`, `pairs out`.
    pub what: String,
    pub frames: u64,
    pub bytes: u64,
    /// Link-ins: mean publish-to-arrival time, in this host's clock.
    pub latency_ms: Option<f64>,
}

/// The link ends of this host, each in its own thread.
pub struct Links {
    stop: Arc<AtomicBool>,
    threads: Vec<(LinkEnd, JoinHandle<anyhow::Result<()>>)>,
    pub stats: Vec<LinkStat>,
}

type Ready = mpsc::Sender<anyhow::Result<Option<u128>>>;

impl Links {
    /// Starts every link end of `host` and returns once all their ports exist (link-ins
    /// first, so that the link-outs know which local publishers to skip).
    /// `clock_offset_ns(host)`: how far `host`'s clock is ahead of this one's.
    pub fn start(
        session: &zenoh::Session,
        spec: &RunSpec,
        host: &str,
        ends: &[LinkEnd],
        clock_offset_ns: impl Fn(&str) -> i64,
    ) -> anyhow::Result<Links> {
        let mut links = Links {
            stop: Arc::new(AtomicBool::new(false)),
            threads: Vec::new(),
            stats: Vec::new(),
        };
        let (ins, outs): (Vec<_>, Vec<_>) =
            ends.iter().partition(|e| matches!(e, LinkEnd::In { .. }));
        let mut skip = HashSet::new();
        for end in ins {
            let LinkEnd::In { channel, from } = end else {
                unreachable!("partitioned")
            };
            let offset = clock_offset_ns(from);
            let (session, spec, channel, from) =
                (session.clone(), spec.clone(), channel.clone(), from.clone());
            if let Some(id) = links.spawn(end, move |stop, counters, ready| {
                link_in(
                    &session, &spec, &channel, &from, offset, &stop, &counters, ready,
                )
            })? {
                skip.insert(id);
            }
        }
        let skip = Arc::new(skip);
        for end in outs {
            let LinkEnd::Out { channel } = end else {
                unreachable!("partitioned")
            };
            let (session, spec, channel, host, skip) = (
                session.clone(),
                spec.clone(),
                channel.clone(),
                host.to_string(),
                skip.clone(),
            );
            links.spawn(end, move |stop, counters, ready| {
                link_out(
                    &session, &spec, &channel, &host, &skip, &stop, &counters, ready,
                )
            })?;
        }
        Ok(links)
    }

    /// Runs `body` in a thread and waits until it says its ports exist (or failed).
    fn spawn(
        &mut self,
        end: &LinkEnd,
        body: impl FnOnce(Arc<AtomicBool>, Arc<LinkCounters>, &Ready) -> anyhow::Result<()>
            + Send
            + 'static,
    ) -> anyhow::Result<Option<u128>> {
        let (tx, rx) = mpsc::channel();
        let counters = Arc::new(LinkCounters::default());
        let (stop, c) = (self.stop.clone(), counters.clone());
        let name = match end {
            LinkEnd::Out { channel } => format!("link-out {channel}"),
            LinkEnd::In { channel, from } => format!("link-in {channel} from {from}"),
        };
        let handle = std::thread::Builder::new()
            .name(name.clone())
            .spawn(move || {
                let result = body(stop, c, &tx);
                if let Err(e) = &result {
                    // Before its ports existed: the starter is waiting for this.
                    let _ = tx.send(Err(anyhow::anyhow!("{e:#}")));
                }
                result
            })
            .with_context(|| format!("start {name}"))?;
        let id = match rx.recv_timeout(Duration::from_secs(30)) {
            Ok(Ok(id)) => id,
            Ok(Err(e)) => return Err(e.context(name)),
            Err(_) => anyhow::bail!("{name}: not ready after 30 s"),
        };
        self.threads.push((end.clone(), handle));
        self.stats.push(LinkStat {
            end: end.clone(),
            counters,
        });
        Ok(id)
    }

    /// The first link end that stopped with an error, if any (a dead link thread would
    /// otherwise stall the run in silence).
    pub fn failed(&mut self) -> Option<anyhow::Error> {
        let i = self.threads.iter().position(|(_, h)| h.is_finished())?;
        let (end, handle) = self.threads.swap_remove(i);
        match handle.join() {
            Ok(Ok(())) => None,
            Ok(Err(e)) => Some(e.context(format!("link {end:?}"))),
            Err(_) => Some(anyhow::anyhow!("link {end:?} panicked")),
        }
    }

    /// Stops every link end and waits for them.
    pub fn stop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for (_, h) in self.threads.drain(..) {
            let _ = h.join();
        }
    }
}

impl Drop for Links {
    fn drop(&mut self) {
        self.stop();
    }
}

#[allow(clippy::too_many_arguments)]
fn link_out(
    session: &zenoh::Session,
    spec: &RunSpec,
    channel: &str,
    host: &str,
    skip: &HashSet<u128>,
    stop: &AtomicBool,
    counters: &LinkCounters,
    ready: &Ready,
) -> anyhow::Result<()> {
    let qos = qos_for(channel, spec.qos());
    let node = IpcNode::without_signals(&spec.pipeline_id, &format!("link-out-{channel}"))?;
    let sub = node.subscriber(channel, &qos)?;
    let key = channel_key(&spec.pipeline_id, channel, host);
    let congestion = if qos.lossless {
        CongestionControl::Block
    } else {
        CongestionControl::Drop
    };
    let publisher = session
        .declare_publisher(key.clone())
        .congestion_control(congestion)
        .wait()
        .map_err(|e| anyhow::anyhow!("declare the Zenoh publisher {key}: {e}"))?;
    let inbox = Inbox::without_signals()?;
    let _ = ready.send(Ok(None));
    while !stop.load(Ordering::Relaxed) {
        inbox.wait(&[&sub], POLL)?;
        while let Some(msg) = sub.receive()? {
            if skip.contains(&msg.publisher_id()) {
                continue;
            }
            let mut frame = Vec::new();
            msg.to_frame(&mut frame);
            drop(msg);
            let len = frame.len() as u64;
            publisher
                .put(frame)
                .wait()
                .map_err(|e| anyhow::anyhow!("put on {key}: {e}"))?;
            counters.frames.fetch_add(1, Ordering::Relaxed);
            counters.bytes.fetch_add(len, Ordering::Relaxed);
        }
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn link_in(
    session: &zenoh::Session,
    spec: &RunSpec,
    channel: &str,
    from: &str,
    clock_offset_ns: i64,
    stop: &AtomicBool,
    counters: &LinkCounters,
    ready: &Ready,
) -> anyhow::Result<()> {
    let qos = qos_for(channel, spec.qos());
    let node = IpcNode::without_signals(&spec.pipeline_id, &format!("link-in-{channel}-{from}"))?;
    let publisher = node.publisher(channel, &qos)?;
    let key = channel_key(&spec.pipeline_id, channel, from);
    let depth = qos.buffer.max(1) * 4;
    let declare = session.declare_subscriber(key.clone());
    let receiver: Box<dyn Fn() -> zenoh::Result<Option<zenoh::sample::Sample>>> = if qos.lossless {
        let sub = declare
            .with(FifoChannel::new(depth))
            .wait()
            .map_err(|e| anyhow::anyhow!("declare the Zenoh subscriber {key}: {e}"))?;
        Box::new(move || sub.recv_timeout(POLL))
    } else {
        let sub = declare
            .with(RingChannel::new(qos.buffer.max(1)))
            .wait()
            .map_err(|e| anyhow::anyhow!("declare the Zenoh subscriber {key}: {e}"))?;
        Box::new(move || sub.recv_timeout(POLL))
    };
    let channel_index = LINK_CHANNELS
        .iter()
        .position(|c| *c == channel)
        .unwrap_or(u16::MAX as usize) as u16;
    let _ = ready.send(Ok(Some(publisher.id())));
    while !stop.load(Ordering::Relaxed) {
        let Some(sample) = receiver().map_err(|e| anyhow::anyhow!("receive on {key}: {e}"))? else {
            continue;
        };
        let bytes = sample.payload().to_bytes();
        let mut latency_ns = None;
        let sent = publisher.send_frame(&bytes, |h| {
            // Every entry into this host's clock; then the link's own entry, from the
            // producer's publish to now.
            let n = h.times().len();
            for t in &mut h.times[..n] {
                t.t_in_ns = shift(t.t_in_ns, clock_offset_ns);
                t.t_out_ns = shift(t.t_out_ns, clock_offset_ns);
            }
            if let Some(last) = h.times().last().copied() {
                let now = now_ns();
                latency_ns = Some(now.saturating_sub(last.t_out_ns));
                h.push_time(StageTime {
                    stage: StageId::Link as u32,
                    role: last.role,
                    replica: channel_index,
                    t_in_ns: last.t_out_ns,
                    t_out_ns: now,
                });
            }
        });
        match sent {
            Ok(_) => {
                counters.frames.fetch_add(1, Ordering::Relaxed);
                counters
                    .bytes
                    .fetch_add(bytes.len() as u64, Ordering::Relaxed);
                if let Some(l) = latency_ns {
                    counters.latency_ns_sum.fetch_add(l, Ordering::Relaxed);
                }
            }
            Err(e @ MsgError::BadHeader { .. }) => {
                counters.malformed.fetch_add(1, Ordering::Relaxed);
                tracing::warn!("link {channel} from {from}: dropped a malformed frame: {e}");
            }
            Err(e) => return Err(e.into()),
        }
    }
    Ok(())
}

/// A time stamp of a host whose clock is `offset_ns` ahead of this one, in this one's clock.
fn shift(t_ns: u64, offset_ns: i64) -> u64 {
    (t_ns as i64 - offset_ns).max(0) as u64
}
