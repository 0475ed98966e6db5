//! Stages on other hosts: the `d3former node` that runs them, and the launcher's side that
//! asks for them, watches them and brings them back.
//!
//! Why a node daemon and not `launch --part NAME` on every host: the plan (the input's
//! clouds and pairs, the scene detected from the first pair) exists only on the sensor host
//! where the input is; a node gets the whole run spec from the launcher, so one command per
//! host is the same for every pipeline, and a node that restarts is handed its part again
//! without anyone re-running a command on that host.
//!
//! Keys (every run's keys hold its pipeline id, so two pipelines on one network never meet):
//!
//! | key | what |
//! |---|---|
//! | `d3former/node/<name>` | liveliness token of a running node |
//! | `d3former/node/<name>/start` | queryable: a [`PartRequest`] in, `ready` (or an error) out |
//! | `d3former/node/<name>/clock` | queryable: the node's wall clock, ns (offset measurement) |
//! | `d3former/run/<pipeline>/launcher` | liveliness token of the launcher while the run lasts |
//! | `d3former/run/<pipeline>/resend` | a node restarted a stage: re-send the unfinished pairs |
//! | `d3former/run/<pipeline>/end` | the run is over: nodes stop their parts |
//! | `d3former/run/<pipeline>/ch/<channel>/<host>` | tensor frames ([`super::link`]) |
//!
//! Each node supervises its own stage processes with the same [`Supervisor`] (restart
//! policy, heartbeat watchdog) as the launcher; the launcher watches the nodes' tokens. A
//! node that is lost (killed, its link down past Zenoh's lease) pauses the run's
//! no-result watchdog; when its token is back the launcher hands it its part again (a node
//! that kept it answers `running`) and the source re-sends every unfinished pair, so each
//! pair still gets exactly one result (the sink keeps the first). A node gone for longer
//! than `node_timeout_ms` ends the run with an error line per unfinished pair. A node keeps
//! its part while the launcher is out of sight, for the same timeout, and stops it at once
//! when the launcher says the run is over.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use d3former_msg::{now_ns, remove_pipeline_files, IpcNode, StageId};
use serde::{Deserialize, Serialize};
use zenoh::handlers::FifoChannel;
use zenoh::sample::SampleKind;
use zenoh::Wait;

use super::config::PipelineConfig;
use super::link::{open_session, Endpoints, LinkEnd, LinkReport, LinkStat, Links};
use super::placement::Placement;
use super::spec::RunSpec;
use super::supervisor::Supervisor;

pub fn node_key(name: &str) -> String {
    format!("d3former/node/{name}")
}
fn launcher_key(pipeline_id: &str) -> String {
    format!("d3former/run/{pipeline_id}/launcher")
}
fn resend_key(pipeline_id: &str) -> String {
    format!("d3former/run/{pipeline_id}/resend")
}
fn end_key(pipeline_id: &str) -> String {
    format!("d3former/run/{pipeline_id}/end")
}

/// What a launcher asks a node to run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PartRequest {
    pub spec: RunSpec,
    pub config: PipelineConfig,
    /// The node's host name.
    pub host: String,
    /// Its stage processes: (stage name, replica, replicas).
    pub procs: Vec<(String, usize, usize)>,
    pub links: Vec<LinkEnd>,
    /// Every host's clock minus the launcher's, ns (the launcher's is 0).
    pub clock_offsets_ns: BTreeMap<String, i64>,
}

/// Parses a request's stage list.
fn proc_refs(procs: &[(String, usize, usize)]) -> anyhow::Result<Vec<super::placement::ProcRef>> {
    procs
        .iter()
        .map(|(name, r, n)| {
            let stage =
                StageId::from_name(name).with_context(|| format!("unknown stage {name:?}"))?;
            Ok((stage, *r, *n))
        })
        .collect()
}

/// One query, one reply's payload (or the error a node replied with).
///
/// A query that no queryable matches ends at once without a reply; that happens when the
/// node's token has reached us before its queryable did (another route, a node that is
/// just starting), so such a query is asked again until `timeout` is spent.
fn ask(
    session: &zenoh::Session,
    key: &str,
    payload: Vec<u8>,
    timeout: Duration,
) -> anyhow::Result<Vec<u8>> {
    let deadline = Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let replies = session
            .get(key)
            .payload(payload.clone())
            .timeout(left.max(Duration::from_millis(100)))
            .wait()
            .map_err(|e| anyhow::anyhow!("query {key}: {e}"))?;
        match replies.recv() {
            Ok(reply) => {
                return match reply.result() {
                    Ok(sample) => Ok(sample.payload().to_bytes().into_owned()),
                    Err(e) => bail!(
                        "{key}: {}",
                        String::from_utf8_lossy(&e.payload().to_bytes())
                    ),
                }
            }
            Err(_) if Instant::now() + Duration::from_millis(50) < deadline => {
                std::thread::sleep(Duration::from_millis(50));
            }
            Err(_) => bail!("{key}: no reply within {timeout:?}"),
        }
    }
}

/// `host`'s clock minus ours: the best of 8 round trips (the reply taken to come half way).
fn clock_offset(session: &zenoh::Session, host: &str) -> anyhow::Result<i64> {
    let key = format!("{}/clock", node_key(host));
    let mut best: Option<(u64, i64)> = None;
    for _ in 0..8 {
        let t0 = now_ns();
        let reply = ask(session, &key, Vec::new(), Duration::from_secs(20))?;
        let t1 = now_ns();
        let remote = u64::from_le_bytes(reply.as_slice().try_into().context("clock reply")?);
        let rtt = t1.saturating_sub(t0);
        let offset = remote as i64 - (t0 / 2 + t1 / 2) as i64;
        if best.is_none_or(|(r, _)| rtt < r) {
            best = Some((rtt, offset));
        }
    }
    Ok(best.map(|b| b.1).unwrap_or(0))
}

/// Which hosts' tokens are present (kept up to date by a liveliness subscriber).
type Alive = Arc<Mutex<BTreeMap<String, bool>>>;

struct RemoteNode {
    host: String,
    request: Vec<u8>,
    /// Since when its token is gone.
    lost_since: Option<Instant>,
    restarts: u32,
}

/// The launcher's side of a run with stages on other hosts.
pub struct RemoteParts {
    session: zenoh::Session,
    pipeline_id: String,
    home: String,
    home_links: Vec<LinkEnd>,
    links: Option<Links>,
    /// What went through this host's link ends (kept after they stop).
    link_stats: Vec<LinkStat>,
    nodes: Vec<RemoteNode>,
    alive: Alive,
    _alive_sub: zenoh::pubsub::Subscriber<()>,
    _token: Option<zenoh::liveliness::LivelinessToken>,
    resends: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    timeout: Duration,
    spec: RunSpec,
    pub clock_offsets_ns: BTreeMap<String, i64>,
}

/// What [`RemoteParts::poll`] saw.
#[derive(Debug, Default, PartialEq, Eq)]
pub struct RemoteStatus {
    /// A node lost its stages and has them again, or restarted one: re-send the unfinished pairs.
    pub resend: bool,
    /// A node is gone right now (the no-result watchdog waits).
    pub waiting: bool,
}

impl RemoteParts {
    /// Opens the session, waits for every node of the placement (up to `node_timeout_ms`)
    /// and measures their clocks. The parts start with [`RemoteParts::start`].
    pub fn connect(
        spec: &RunSpec,
        cfg: &PipelineConfig,
        placement: &Placement,
    ) -> anyhow::Result<Self> {
        let session = open_session(&cfg.link)?;
        let alive: Alive = Arc::default();
        let watch = alive.clone();
        let alive_sub = session
            .liveliness()
            .declare_subscriber("d3former/node/*")
            .history(true)
            .callback(move |sample| {
                let host = sample
                    .key_expr()
                    .as_str()
                    .rsplit('/')
                    .next()
                    .unwrap_or("")
                    .to_string();
                if let Ok(mut a) = watch.lock() {
                    a.insert(host, sample.kind() == SampleKind::Put);
                }
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("watch the nodes: {e}"))?;
        let timeout = Duration::from_millis(cfg.node_timeout_ms.max(1000));
        let remote: Vec<String> = placement.remote_hosts().cloned().collect();
        let deadline = Instant::now() + timeout;
        for host in &remote {
            while !is_alive(&alive, host) {
                if Instant::now() > deadline {
                    bail!(
                        "no node {host:?} answered within {timeout:?} (start `d3former node --name {host}` there; the launcher's link: {:?})",
                        cfg.link
                    );
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        }
        let mut clock_offsets_ns = BTreeMap::from([(placement.home.clone(), 0)]);
        for host in &remote {
            clock_offsets_ns.insert(host.clone(), clock_offset(&session, host)?);
        }
        let resends = session
            .declare_subscriber(resend_key(&spec.pipeline_id))
            .with(FifoChannel::new(64))
            .wait()
            .map_err(|e| anyhow::anyhow!("subscribe to re-send requests: {e}"))?;
        let mut nodes = Vec::new();
        for host in &remote {
            let request = PartRequest {
                spec: spec.clone(),
                config: cfg.clone(),
                host: host.clone(),
                procs: placement.procs[host]
                    .iter()
                    .map(|(s, r, n)| (s.name().to_string(), *r, *n))
                    .collect(),
                links: placement.links.get(host).cloned().unwrap_or_default(),
                clock_offsets_ns: clock_offsets_ns.clone(),
            };
            nodes.push(RemoteNode {
                host: host.clone(),
                request: serde_json::to_vec(&request)?,
                lost_since: None,
                restarts: 0,
            });
        }
        Ok(RemoteParts {
            session,
            pipeline_id: spec.pipeline_id.clone(),
            home: placement.home.clone(),
            home_links: placement
                .links
                .get(&placement.home)
                .cloned()
                .unwrap_or_default(),
            links: None,
            link_stats: Vec::new(),
            nodes,
            alive,
            _alive_sub: alive_sub,
            _token: None,
            resends,
            timeout,
            spec: spec.clone(),
            clock_offsets_ns,
        })
    }

    /// Starts this host's link ends and every node's part (call once this host's consumers
    /// are ready and before the source starts).
    pub fn start(&mut self) -> anyhow::Result<()> {
        let token = self
            .session
            .liveliness()
            .declare_token(launcher_key(&self.pipeline_id))
            .wait()
            .map_err(|e| anyhow::anyhow!("declare the run's token: {e}"))?;
        self._token = Some(token);
        let offsets = self.clock_offsets_ns.clone();
        let links = Links::start(
            &self.session,
            &self.spec,
            &self.home,
            &self.home_links,
            move |h| offsets.get(h).copied().unwrap_or(0),
        )?;
        self.link_stats = links.stats.clone();
        self.links = Some(links);
        for node in &self.nodes {
            start_part(&self.session, node)?;
        }
        Ok(())
    }

    /// Takes the nodes' news: lost, back (their part started again), re-send requests, a
    /// failed link end. Fails when a node has been gone for longer than the timeout.
    pub fn poll(&mut self) -> anyhow::Result<RemoteStatus> {
        let mut status = RemoteStatus::default();
        while let Ok(Some(_)) = self.resends.try_recv() {
            status.resend = true;
        }
        if let Some(e) = self.links.as_mut().and_then(|l| l.failed()) {
            return Err(e);
        }
        for node in &mut self.nodes {
            let up = is_alive(&self.alive, &node.host);
            match (up, node.lost_since) {
                (false, None) => {
                    tracing::warn!(
                        "node {} is gone: waiting up to {:?} for it",
                        node.host,
                        self.timeout
                    );
                    node.lost_since = Some(Instant::now());
                    status.waiting = true;
                }
                (false, Some(since)) => {
                    if since.elapsed() > self.timeout {
                        bail!("node {} gone for {:?}", node.host, since.elapsed());
                    }
                    status.waiting = true;
                }
                (true, Some(since)) => {
                    start_part(&self.session, node)?;
                    node.restarts += 1;
                    node.lost_since = None;
                    tracing::warn!(
                        "node {} back after {:.1?}: its part runs again (restart {})",
                        node.host,
                        since.elapsed(),
                        node.restarts
                    );
                    status.resend = true;
                }
                (true, None) => {}
            }
        }
        Ok(status)
    }

    /// How many times a node's part was started again.
    pub fn restarts(&self) -> u32 {
        self.nodes.iter().map(|n| n.restarts).sum()
    }

    /// What went through each link end of this host.
    pub fn link_stats(&self) -> Vec<LinkReport> {
        use std::sync::atomic::Ordering::Relaxed;
        self.link_stats
            .iter()
            .map(|s| {
                let frames = s.counters.frames.load(Relaxed);
                let what = match &s.end {
                    LinkEnd::Out { channel } => format!("{channel} out"),
                    LinkEnd::In { channel, from } => format!("{channel} in from {from}"),
                };
                let latency = matches!(s.end, LinkEnd::In { .. }).then(|| {
                    s.counters.latency_ns_sum.load(Relaxed) as f64 / frames.max(1) as f64 / 1e6
                });
                let channel = match &s.end {
                    LinkEnd::Out { channel } | LinkEnd::In { channel, .. } => channel.clone(),
                };
                LinkReport {
                    channel,
                    what,
                    frames,
                    bytes: s.counters.bytes.load(Relaxed),
                    latency_ms: latency,
                }
            })
            .collect()
    }

    /// Tells every node the run is over (they stop their parts), ends the run's token and
    /// this host's links.
    pub fn stop(&mut self) {
        if self._token.is_some() {
            let _ = self
                .session
                .put(end_key(&self.pipeline_id), Vec::<u8>::new())
                .wait();
        }
        if let Some(t) = self._token.take() {
            let _ = t.undeclare().wait();
        }
        if let Some(mut l) = self.links.take() {
            l.stop();
        }
    }
}

impl Drop for RemoteParts {
    fn drop(&mut self) {
        self.stop();
    }
}

fn is_alive(alive: &Alive, host: &str) -> bool {
    alive
        .lock()
        .map(|a| a.get(host) == Some(&true))
        .unwrap_or(false)
}

fn start_part(session: &zenoh::Session, node: &RemoteNode) -> anyhow::Result<()> {
    let key = format!("{}/start", node_key(&node.host));
    ask(
        session,
        &key,
        node.request.clone(),
        Duration::from_secs(120),
    )
    .with_context(|| format!("start the part of node {}", node.host))?;
    Ok(())
}

/// `d3former node`: serves parts until SIGINT / SIGTERM.
/// `allow_commands`: also run a stage's `command` (a program the request names) instead
/// of refusing such a request; a node trusts whoever reaches its endpoint with what to
/// start, so by default it starts only its own `d3former stage` processes.
pub fn run_node(name: &str, endpoints: &Endpoints, allow_commands: bool) -> anyhow::Result<()> {
    anyhow::ensure!(
        !name.is_empty()
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_'),
        "node name {name:?}: use letters, digits, - and _"
    );
    super::stage_ctx::quiet_iceoryx();
    let session = open_session(endpoints)?;
    let _clock = session
        .declare_queryable(format!("{}/clock", node_key(name)))
        .callback(|q| {
            let _ = q
                .reply(q.key_expr().clone(), now_ns().to_le_bytes().to_vec())
                .wait();
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("declare the clock queryable: {e}"))?;
    let starts = session
        .declare_queryable(format!("{}/start", node_key(name)))
        .with(FifoChannel::new(16))
        .wait()
        .map_err(|e| anyhow::anyhow!("declare the start queryable: {e}"))?;
    // The token says "ready", so it comes after the queryables: a launcher that sees it
    // and asks for the clock at once must find the clock queryable there (declarations
    // reach a peer in the order they were made).
    let _token = session
        .liveliness()
        .declare_token(node_key(name))
        .wait()
        .map_err(|e| anyhow::anyhow!("declare the node's token: {e}"))?;
    // The one watcher of SIGINT / SIGTERM in this process (the parts' nodes leave them alone).
    let signals = IpcNode::new(&format!("node-{name}"), "node")?;
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    tracing::info!("node {name} up ({endpoints:?})");
    let mut parts: BTreeMap<String, std::thread::JoinHandle<()>> = BTreeMap::new();
    while !signals.stop_requested() {
        parts.retain(|_, h| !h.is_finished());
        let query = match starts.recv_timeout(Duration::from_millis(200)) {
            Ok(Some(query)) => query,
            Ok(None) => continue,
            Err(e) => anyhow::bail!("node {name}: the start queryable closed: {e}"),
        };
        let request = query
            .payload()
            .map(|p| p.to_bytes().into_owned())
            .unwrap_or_default();
        let request: PartRequest = match serde_json::from_slice(&request) {
            Ok(r) => r,
            Err(e) => {
                let _ = query
                    .reply_err(format!("node {name}: bad part request: {e}"))
                    .wait();
                continue;
            }
        };
        let pid = request.spec.pipeline_id.clone();
        if let Some((stage, _, _)) = request.procs.iter().find(|(stage, _, _)| {
            !allow_commands && !request.config.stage(stage).command.is_empty()
        }) {
            let _ = query
                .reply_err(format!(
                    "node {name}: stage {stage} has a `command`; this node runs only its own stages (start it with --allow-commands)"
                ))
                .wait();
            continue;
        }
        if parts.contains_key(&pid) {
            // Still running it (the launcher lost sight of this node for a moment).
            let _ = query.reply(query.key_expr().clone(), "running").wait();
            continue;
        }
        let (tx, rx) = std::sync::mpsc::channel();
        let session = session.clone();
        let stop = stop.clone();
        let handle = std::thread::spawn(move || {
            let pid = request.spec.pipeline_id.clone();
            if let Err(e) = run_part(&session, request, &stop, &tx) {
                tracing::error!("part of pipeline {pid}: {e:#}");
                let _ = tx.send(Err(format!("{e:#}")));
            }
        });
        let answer = rx
            .recv()
            .unwrap_or_else(|_| Err("the part ended before it was ready".into()));
        match answer {
            Ok(()) => {
                let _ = query.reply(query.key_expr().clone(), "ready").wait();
                parts.insert(pid, handle);
            }
            Err(e) => {
                let _ = query.reply_err(e).wait();
            }
        }
    }
    tracing::info!(
        "node {name}: stop requested; stopping {} part(s)",
        parts.len()
    );
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    for (_, h) in parts {
        let _ = h.join();
    }
    drop(signals);
    remove_pipeline_files(&format!("node-{name}"));
    Ok(())
}

/// Runs one part: its stages under a local supervisor, its link ends; until the launcher's
/// token is gone or the node is stopped.
fn run_part(
    session: &zenoh::Session,
    request: PartRequest,
    stop: &std::sync::atomic::AtomicBool,
    ready: &std::sync::mpsc::Sender<Result<(), String>>,
) -> anyhow::Result<()> {
    let mut spec = request.spec.clone();
    let pid = spec.pipeline_id.clone();
    let run_dir = part_dir(&pid, &request.host);
    std::fs::create_dir_all(&run_dir).with_context(|| format!("create {}", run_dir.display()))?;
    // This host's files: the launcher's paths mean nothing here.
    spec.run_dir = run_dir.clone();
    spec.results_path = run_dir.join("results.jsonl");
    spec.summary_path = run_dir.join("summary.json");
    spec.trace_path = None;
    spec.mcap_path = None;
    let spec_path = run_dir.join("run.json");
    spec.write(&spec_path)?;
    // The launcher's token: present, or gone since when. A launcher out of sight for
    // longer than the run's node timeout has ended (or crashed): the part stops. Until then
    // the part keeps running, so a link that comes back finds it as it was.
    let launcher_gone: Arc<Mutex<Option<Instant>>> = Arc::default();
    let flag = launcher_gone.clone();
    let _watch = session
        .liveliness()
        .declare_subscriber(launcher_key(&pid))
        .history(true)
        .callback(move |s| {
            if let Ok(mut gone) = flag.lock() {
                *gone = match s.kind() {
                    SampleKind::Delete => gone.or(Some(Instant::now())),
                    SampleKind::Put => None,
                };
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("watch the launcher: {e}"))?;
    // The launcher says so when the run is over (its token going could be a link).
    let ended = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = ended.clone();
    let _end = session
        .declare_subscriber(end_key(&pid))
        .callback(move |_| flag.store(true, std::sync::atomic::Ordering::Relaxed))
        .wait()
        .map_err(|e| anyhow::anyhow!("watch for the run's end: {e}"))?;
    let resend = session
        .declare_publisher(resend_key(&pid))
        .wait()
        .map_err(|e| anyhow::anyhow!("declare the re-send publisher: {e}"))?;
    let procs = proc_refs(&request.procs)?;
    let result = (|| {
        let mut sup =
            Supervisor::with_procs(spec.clone(), &spec_path, &request.config, &procs, false)?;
        sup.resend_with(Box::new(move || {
            resend
                .put(Vec::<u8>::new())
                .wait()
                .map_err(|e| anyhow::anyhow!("ask the launcher to re-send: {e}"))
        }));
        sup.start()?;
        let host = request.host.clone();
        let offsets = request.clock_offsets_ns.clone();
        let own = offsets.get(&host).copied().unwrap_or(0);
        let mut links = Links::start(session, &spec, &host, &request.links, move |h| {
            offsets.get(h).copied().unwrap_or(0) - own
        })?;
        let _ = ready.send(Ok(()));
        tracing::info!(
            "pipeline {pid}: part {host} runs {} stage process(es), {} link end(s)",
            procs.len(),
            request.links.len()
        );
        let timeout = Duration::from_millis(request.config.node_timeout_ms.max(1000));
        let mut warned = false;
        let outcome = sup.supervise_part(&mut || {
            if let Some(e) = links.failed() {
                return Err(e);
            }
            let gone = launcher_gone.lock().map(|g| *g).unwrap_or(None);
            if gone.is_some() != warned {
                warned = gone.is_some();
                if warned {
                    tracing::warn!(
                        "pipeline {pid}: the launcher is out of sight; waiting up to {timeout:?}"
                    );
                } else {
                    tracing::info!("pipeline {pid}: the launcher is back");
                }
            }
            Ok(!stop.load(std::sync::atomic::Ordering::Relaxed)
                && !ended.load(std::sync::atomic::Ordering::Relaxed)
                && gone.is_none_or(|since| since.elapsed() < timeout))
        });
        links.stop();
        sup.stop();
        outcome
    })();
    let _ = std::fs::remove_dir_all(&run_dir);
    remove_pipeline_files(&pid);
    tracing::info!("pipeline {pid}: part {} ended", request.host);
    result.map(|_| ())
}

/// Where a node keeps a part's files (for tests and tools).
pub fn part_dir(pipeline_id: &str, host: &str) -> PathBuf {
    std::env::temp_dir().join(format!("d3former-part-{pipeline_id}-{host}"))
}
