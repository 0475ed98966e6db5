//! Starts the stage processes, restarts them by policy, and stops them.
//!
//! Start: every consumer first, each until its ready file appears, the source last (so no
//! message is published before its subscribers exist). Run: polls the children; a child
//! that dies is restarted per its [`Restart`] policy with exponential backoff, after the
//! dead node's iceoryx2 resources are cleaned (a dead subscriber would otherwise block a
//! lossless publisher, docs/method.md §15) and then the source is told to re-send every unfinished
//! pair. A stage that exits 0 while the run is not over (only the source and the sink end
//! by themselves) counts as a failure.
//!
//! Watchdogs: every stage beats from its main loop ([`HeartbeatMonitor`]); one that sends
//! no beat for `max(hang_ms, 4 x the longest gap between its beats so far)` (stopped,
//! looping, deadlocked) is killed with SIGKILL and restarted by its policy. When no result
//! came for `watchdog_ms` the unfinished pairs are re-sent, at most `max_resends` times in a
//! row. A run that gives up (a stage out of restarts, re-sends exhausted) stops every stage
//! and gives each unfinished pair an error line with the reason, so every run ends and every
//! pair has its line. Stop: SIGTERM, then SIGKILL after a grace period, then dead-node
//! cleanup.
//!
//! While it runs, the supervisor keeps `<results stem>.pids.json` beside `results.jsonl`
//! up to date ([`pids_path`]): the pipeline id, the run spec and the pid of every stage
//! process, rewritten on every (re)start, so tools and tests can find the processes.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use d3former_msg::{HeartbeatMonitor, IpcNode, MsgHeader, MsgKind, StageId, TensorPublisher};

use super::codec::{send_empty, Envelope};
use super::config::{PipelineConfig, Restart, StageConfig};
use super::dag::{qos_for, CONTROL};
use super::placement::ProcRef;
use super::remote::RemoteParts;
use super::results::{error_line, finished_pairs, LinesWriter, ResultsTail};
use super::spec::RunSpec;
use super::stage_ctx::{fatal_path, FATAL_EXIT, HEARTBEAT_SLOT_ENV, READY_FILE_ENV};
use crate::progress::PairsBar;
use d3former_model::RegistrationFailed;

const READY_TIMEOUT: Duration = Duration::from_secs(60);
const STOP_GRACE: Duration = Duration::from_secs(3);
const TICK: Duration = Duration::from_millis(50);

struct Proc {
    stage: StageId,
    replica: usize,
    replicas: usize,
    cfg: StageConfig,
    child: Option<Child>,
    restarts: u32,
    /// Exited successfully and is not to be restarted.
    finished: bool,
    /// When its last heartbeat arrived (from readiness on).
    last_beat: Option<Instant>,
    /// The longest gap between two of its beats so far (the deadline scales with it).
    longest_gap: Duration,
    /// Killed by the heartbeat watchdog (its exit is logged as such).
    hung: bool,
}

impl Proc {
    fn name(&self) -> String {
        format!("{} #{}", self.stage.name(), self.replica)
    }

    /// How long it may go without a beat.
    fn deadline(&self) -> Duration {
        Duration::from_millis(self.cfg.hang_ms.max(1)).max(self.longest_gap * 4)
    }
}

/// A stage hit an error that restarting cannot mend ([`super::stage_ctx::Fatal`]).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct FatalStage(String);

/// How a supervised run ended.
#[derive(Debug, PartialEq, Eq)]
pub enum Outcome {
    /// The sink finished: every pair has a line.
    Finished,
    /// SIGINT / SIGTERM reached the launcher.
    Interrupted,
}

pub struct Supervisor {
    spec: RunSpec,
    spec_path: PathBuf,
    exe: PathBuf,
    node: IpcNode,
    control: TensorPublisher,
    heartbeats: HeartbeatMonitor,
    procs: Vec<Proc>,
    watchdog: Duration,
    max_resends: u32,
    /// Restarts done so far (all stages).
    pub restarts: u32,
    pids_path: PathBuf,
    /// Pairs done / total on stderr (only drawn on a terminal).
    bar: Option<PairsBar>,
    /// How a restarted stage's lost work is asked for again (a node's part asks the
    /// launcher over Zenoh); `None`: `Resend` on the local control channel.
    resend_via: Option<Box<dyn Fn() -> anyhow::Result<()>>>,
    /// The stages on other hosts ([`RemoteParts`]).
    remote: Option<RemoteParts>,
}

/// The binary stages start from: this very build, even when the file was rebuilt or removed
/// since the launcher started (`/proc/self/exe` names the running image's inode), so one run
/// never mixes two builds.
fn own_binary() -> anyhow::Result<PathBuf> {
    let proc_exe = Path::new("/proc/self/exe");
    if proc_exe.exists() {
        return Ok(proc_exe.to_path_buf());
    }
    std::env::current_exe().context("locate the d3former binary")
}

/// Where a run with results at `results_path` lists its processes.
pub fn pids_path(results_path: &Path) -> PathBuf {
    let stem = results_path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "results".into());
    results_path.with_file_name(format!("{stem}.pids.json"))
}

/// One entry of the pids file.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct StagePid {
    pub stage: String,
    pub replica: usize,
    pub pid: u32,
    pub restarts: u32,
}

/// The pids file: who runs pipeline `pipeline`.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct PidsFile {
    pub pipeline: String,
    pub launcher_pid: u32,
    pub run_spec: PathBuf,
    pub stages: Vec<StagePid>,
}

impl Supervisor {
    /// Supervises the stage processes `procs` (stage, replica, replica count) of this host.
    /// `signals`: this supervisor is its process's watcher of SIGINT / SIGTERM (a node's
    /// parts leave that to the node, [`IpcNode::without_signals`]).
    pub fn with_procs(
        spec: RunSpec,
        spec_path: &Path,
        cfg: &PipelineConfig,
        procs: &[ProcRef],
        signals: bool,
    ) -> anyhow::Result<Self> {
        super::stage_ctx::quiet_iceoryx();
        let node = if signals {
            IpcNode::new(&spec.pipeline_id, "supervisor")?
        } else {
            IpcNode::without_signals(&spec.pipeline_id, "supervisor")?
        };
        let control = node.publisher(CONTROL, &qos_for(CONTROL, spec.qos()))?;
        let heartbeats = node.heartbeat_monitor()?;
        let procs = procs
            .iter()
            .map(|&(stage, replica, replicas)| Proc {
                stage,
                replica,
                replicas,
                cfg: cfg.stage(stage.name()),
                child: None,
                restarts: 0,
                finished: false,
                last_beat: None,
                longest_gap: Duration::ZERO,
                hung: false,
            })
            .collect();
        Ok(Supervisor {
            spec_path: spec_path.to_path_buf(),
            exe: own_binary()?,
            node,
            control,
            heartbeats,
            procs,
            watchdog: Duration::from_millis(cfg.watchdog_ms.max(1000)),
            max_resends: cfg.max_resends,
            restarts: 0,
            pids_path: pids_path(&spec.results_path),
            spec,
            bar: None,
            resend_via: None,
            remote: None,
        })
    }

    /// A node's part: a restarted stage's work is asked for again with `f` (over Zenoh)
    /// instead of on the local control channel.
    pub fn resend_with(&mut self, f: Box<dyn Fn() -> anyhow::Result<()>>) {
        self.resend_via = Some(f);
    }

    /// The launcher of a multi-host run: [`Supervisor::start`] starts the remote parts
    /// (after this host's consumers, before the source), [`Supervisor::run`] watches them.
    pub fn with_remote(&mut self, remote: RemoteParts) {
        self.remote = Some(remote);
    }

    /// Restarts of the remote parts (a node lost and back).
    pub fn remote_restarts(&self) -> u32 {
        self.remote.as_ref().map_or(0, |r| r.restarts())
    }

    /// What went over this host's links.
    pub fn link_stats(&self) -> Vec<super::link::LinkReport> {
        self.remote.as_ref().map_or(Vec::new(), |r| r.link_stats())
    }

    /// Turns the progress bar on (it stays off anyway when stderr is not a terminal). Call
    /// before [`Supervisor::start`]: with the bar on, the stages' stderr comes through this
    /// process so their log lines do not overwrite the bar.
    pub fn show_progress(&mut self, on: bool) {
        let bar = PairsBar::new(self.spec.plan.pairs.len(), !on);
        self.bar = bar.is_on().then_some(bar);
    }

    fn spawn(&mut self, i: usize) -> anyhow::Result<()> {
        let p = &self.procs[i];
        let ready = self.spec.ready_path(p.stage.name(), p.replica);
        let _ = std::fs::remove_file(&ready);
        let mut cmd = if p.cfg.command.is_empty() {
            let mut c = Command::new(&self.exe);
            c.arg0("d3former").args(["stage", p.stage.name()]);
            c
        } else {
            let mut c = Command::new(&p.cfg.command[0]);
            c.args(&p.cfg.command[1..]);
            c
        };
        cmd.arg("--pipeline")
            .arg(&self.spec.pipeline_id)
            .arg("--run")
            .arg(&self.spec_path);
        cmd.args([
            "--replica",
            &p.replica.to_string(),
            "--replicas",
            &p.replicas.to_string(),
        ]);
        if let Some(preset) = &p.cfg.preset {
            cmd.args(["--preset", preset]);
        }
        if let Some(model) = &p.cfg.model {
            cmd.args(["--model", model]);
        }
        cmd.env(HEARTBEAT_SLOT_ENV, i.to_string())
            .env(READY_FILE_ENV, &ready);
        if let Some(threads) = p.cfg.threads {
            cmd.env("RAYON_NUM_THREADS", threads.max(1).to_string());
        }
        cmd.stdin(Stdio::null());
        // Stages log at the launcher's level (`RUST_LOG` is passed on when the user set it).
        if std::env::var_os("RUST_LOG").is_none() {
            cmd.env("RUST_LOG", crate::logging::directives());
        }
        if self.bar.is_some() {
            cmd.stderr(Stdio::piped());
        }
        // SAFETY: prctl is async-signal-safe; the child dies with the launcher.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        let mut child = cmd
            .spawn()
            .with_context(|| format!("start stage {}", p.stage.name()))?;
        if let Some(err) = child.stderr.take() {
            forward_lines(err);
        }
        let deadline = Instant::now() + READY_TIMEOUT;
        let stage = p.stage;
        self.procs[i].child = Some(child);
        while !ready.exists() {
            if let Some(status) = self.procs[i]
                .child
                .as_mut()
                .and_then(|c| c.try_wait().ok().flatten())
            {
                bail!(
                    "stage {} exited before it was ready ({status})",
                    stage.name()
                );
            }
            if Instant::now() > deadline || self.node.stop_requested() {
                bail!("stage {} not ready after {READY_TIMEOUT:?}", stage.name());
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let p = &mut self.procs[i];
        (p.last_beat, p.longest_gap, p.hung) = (Some(Instant::now()), Duration::ZERO, false);
        self.write_pids()
    }

    /// Rewrites the pids file (write + rename, so a reader never sees half a file).
    fn write_pids(&self) -> anyhow::Result<()> {
        let stages = self
            .procs
            .iter()
            .filter_map(|p| {
                let pid = p.child.as_ref()?.id();
                Some(StagePid {
                    stage: p.stage.name().to_string(),
                    replica: p.replica,
                    pid,
                    restarts: p.restarts,
                })
            })
            .collect();
        let file = PidsFile {
            pipeline: self.spec.pipeline_id.clone(),
            launcher_pid: std::process::id(),
            run_spec: self.spec_path.clone(),
            stages,
        };
        let tmp = self.pids_path.with_extension("json.tmp");
        std::fs::write(&tmp, serde_json::to_string_pretty(&file)?)
            .with_context(|| format!("write {}", tmp.display()))?;
        std::fs::rename(&tmp, &self.pids_path)
            .with_context(|| format!("write {}", self.pids_path.display()))
    }

    /// Starts every stage (source last).
    pub fn start(&mut self) -> anyhow::Result<()> {
        self.node.cleanup_dead_nodes();
        let (sources, others): (Vec<usize>, Vec<usize>) =
            (0..self.procs.len()).partition(|&i| self.procs[i].stage == StageId::Source);
        for i in others {
            if let Err(e) = self.spawn(i) {
                self.stop();
                return Err(e);
            }
        }
        if let Some(remote) = &mut self.remote {
            if let Err(e) = remote.start() {
                self.stop();
                return Err(e);
            }
        }
        for i in sources {
            if let Err(e) = self.spawn(i) {
                self.stop();
                return Err(e);
            }
        }
        Ok(())
    }

    fn resend(&self) -> anyhow::Result<()> {
        if let Some(f) = &self.resend_via {
            return f();
        }
        let base = MsgHeader::default();
        let env = Envelope {
            base: &base,
            kind: MsgKind::Resend,
            sender: StageId::Supervisor,
            time: None,
        };
        Ok(send_empty(&self.control, env)?)
    }

    /// Supervises until the sink finishes or a stop signal arrives. When the run gives up,
    /// every stage is stopped and each unfinished pair gets an error line with the reason.
    pub fn run(&mut self) -> anyhow::Result<Outcome> {
        match self.supervise() {
            // A stage's output cannot be written: no error lines either (they could not be
            // written for the same reason), the message names the file; exit 2.
            Err(e) if e.is::<FatalStage>() => {
                self.stop();
                Err(e)
            }
            Err(e) => {
                self.stop();
                let why = format!("the pipeline gave up: {e:#}");
                match self.record_unfinished(&why) {
                    // The inputs were fine; the registrations did not happen: exit 1.
                    Ok(n) => Err(e.context(RegistrationFailed(format!(
                        "the pipeline gave up; {n} unfinished pairs got an error line"
                    )))),
                    Err(w) => {
                        tracing::error!("could not record the unfinished pairs: {w:#}");
                        Err(e)
                    }
                }
            }
            ok => ok,
        }
    }

    fn supervise(&mut self) -> anyhow::Result<Outcome> {
        let mut tail = ResultsTail::new(&self.spec.results_path);
        let mut last_count = tail.poll();
        let mut last_progress = Instant::now();
        let mut resends = 0u32;
        loop {
            if self.node.stop_requested() {
                self.stop();
                return Ok(Outcome::Interrupted);
            }
            self.check_heartbeats()?;
            if self.reap_exits()? {
                self.stop();
                return Ok(Outcome::Finished);
            }
            if let Some(remote) = &mut self.remote {
                let status = remote.poll()?;
                if status.resend {
                    self.resend()?;
                }
                if status.waiting || status.resend {
                    // No result is due while a node is away or just back.
                    (last_progress, resends) = (Instant::now(), 0);
                }
            }
            let count = tail.poll();
            if let Some(bar) = &self.bar {
                bar.set_done(count);
            }
            if count != last_count {
                (last_count, last_progress, resends) = (count, Instant::now(), 0);
            } else if last_progress.elapsed() > self.watchdog {
                if resends >= self.max_resends {
                    bail!(
                        "no result for {:?} after {resends} re-sends of the unfinished pairs",
                        self.watchdog
                    );
                }
                resends += 1;
                tracing::warn!(
                    "no result for {:?}: re-sending unfinished pairs ({resends} of {})",
                    self.watchdog,
                    self.max_resends
                );
                self.resend()?;
                last_progress = Instant::now();
            }
            std::thread::sleep(TICK);
        }
    }

    /// A node's part: supervises this host's stages (restarts, heartbeat watchdog) while
    /// `keep_going` says so; the launcher's supervisor decides when the run is over.
    pub fn supervise_part(
        &mut self,
        keep_going: &mut dyn FnMut() -> anyhow::Result<bool>,
    ) -> anyhow::Result<Outcome> {
        loop {
            if !keep_going()? {
                self.stop();
                return Ok(Outcome::Finished);
            }
            self.check_heartbeats()?;
            self.reap_exits()?;
            std::thread::sleep(TICK);
        }
    }

    /// Handles every stage process that exited (restart by policy, or the run's end);
    /// `true` once the sink has finished.
    fn reap_exits(&mut self) -> anyhow::Result<bool> {
        for i in 0..self.procs.len() {
            let Some(status) = self.procs[i]
                .child
                .as_mut()
                .and_then(|c| c.try_wait().ok().flatten())
            else {
                continue;
            };
            self.procs[i].child = None;
            self.on_exit(i, status)?;
            if self.procs[i].stage == StageId::Sink && self.procs[i].finished {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// Takes the beats that arrived and kills every stage past its deadline (its exit is
    /// then handled like any other failure).
    fn check_heartbeats(&mut self) -> anyhow::Result<()> {
        let now = Instant::now();
        let procs = &mut self.procs;
        self.heartbeats.drain(|slot| {
            if let Some(p) = procs.get_mut(slot) {
                if let Some(last) = p.last_beat {
                    p.longest_gap = p.longest_gap.max(now - last);
                }
                if p.child.is_some() {
                    p.last_beat = Some(now);
                }
            }
        })?;
        for p in procs.iter_mut() {
            let (Some(child), Some(last)) = (&p.child, p.last_beat) else {
                continue;
            };
            let silent = now - last;
            if silent > p.deadline() {
                tracing::warn!(
                    "stage {} sent no heartbeat for {silent:.1?} (deadline {:?}): hung, killing it",
                    p.name(),
                    p.deadline()
                );
                // SAFETY: plain kill(2) on our own child's pid; SIGKILL also ends a stopped
                // process.
                unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGKILL) };
                (p.last_beat, p.hung) = (None, true);
            }
        }
        Ok(())
    }

    /// Appends an error line for every planned pair without a line (the sink is stopped,
    /// so this process is the only writer).
    fn record_unfinished(&self, why: &str) -> anyhow::Result<usize> {
        let path = &self.spec.results_path;
        let done: std::collections::HashSet<u64> = finished_pairs(path).into_iter().collect();
        let plan = &self.spec.plan;
        let mut text = String::new();
        if std::fs::read(path).is_ok_and(|b| b.last().is_some_and(|&c| c != b'\n')) {
            text.push('\n'); // a line the killed sink left half written ends here
        }
        let mut n = 0;
        for pair in (0..plan.pairs.len() as u64).filter(|p| !done.contains(p)) {
            text.push_str(&serde_json::to_string(&error_line(plan, pair, why))?);
            text.push('\n');
            n += 1;
        }
        LinesWriter::open(path)?.append(&text)?;
        Ok(n)
    }

    fn on_exit(&mut self, i: usize, status: ExitStatus) -> anyhow::Result<()> {
        if status.code() == Some(FATAL_EXIT) {
            let p = &self.procs[i];
            let file = fatal_path(&self.spec.run_dir, p.stage.name(), p.replica);
            let why = std::fs::read_to_string(&file).unwrap_or_else(|_| status.to_string());
            return Err(anyhow::Error::new(FatalStage(format!(
                "stage {}: {why}",
                p.name()
            ))));
        }
        let p = &mut self.procs[i];
        let name = p.name();
        // Only the source (all pairs done) and the sink (all lines written) end by
        // themselves; any other stage that exits 0 mid-run has stopped working.
        let ends_by_itself = matches!(p.stage, StageId::Sink | StageId::Source);
        let failed = !status.success() || !ends_by_itself;
        // `always` once restarted stages that exit 0; such an exit is a failure now, so it
        // and `on-failure` agree.
        let restart = match p.cfg.restart {
            Restart::Never => false,
            Restart::OnFailure | Restart::Always => failed,
        };
        if !failed {
            p.finished = true;
            return Ok(());
        }
        let status = match (p.hung, status.success()) {
            (true, _) => format!("{status}, killed by the heartbeat watchdog"),
            (false, true) => format!("{status} while the run was not over"),
            (false, false) => status.to_string(),
        };
        p.last_beat = None;
        if !restart {
            bail!("stage {name} failed ({status}) and its restart policy is never");
        }
        if p.restarts >= p.cfg.max_restarts {
            bail!(
                "stage {name} failed ({status}) after {} restarts",
                p.restarts
            );
        }
        let backoff =
            Duration::from_millis(p.cfg.backoff_ms.saturating_mul(1 << p.restarts.min(10)));
        p.restarts += 1;
        self.restarts += 1;
        tracing::warn!(
            "stage {name} exited ({status}); restart {} in {backoff:?}",
            p.restarts
        );
        let cleaned = self.node.cleanup_dead_nodes();
        tracing::info!("cleaned {cleaned} dead iceoryx2 node(s)");
        std::thread::sleep(backoff);
        self.spawn(i)?;
        if self.procs[i].stage != StageId::Source {
            self.resend()?;
        }
        Ok(())
    }

    /// SIGTERM to every child, SIGKILL after the grace period, then dead-node cleanup.
    pub fn stop(&mut self) {
        for p in &self.procs {
            if let Some(c) = &p.child {
                // SAFETY: plain kill(2) on our own child's pid.
                unsafe { libc::kill(c.id() as libc::pid_t, libc::SIGTERM) };
            }
        }
        let deadline = Instant::now() + STOP_GRACE;
        for p in &mut self.procs {
            if let Some(mut c) = p.child.take() {
                while c.try_wait().ok().flatten().is_none() && Instant::now() < deadline {
                    std::thread::sleep(Duration::from_millis(10));
                }
                if c.try_wait().ok().flatten().is_none() {
                    let _ = c.kill();
                    let _ = c.wait();
                }
            }
        }
        self.node.cleanup_dead_nodes();
        if let Some(remote) = &mut self.remote {
            remote.stop();
        }
    }
}

/// Copies a stage's stderr line by line to ours, around the progress bar (one thread per
/// stage process; it ends when the process closes its stderr).
fn forward_lines(err: std::process::ChildStderr) {
    std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(err).split(b'\n') {
            let Ok(mut line) = line else { break };
            line.push(b'\n');
            let _ = crate::logging::write_stderr(&line);
        }
    });
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        if self.procs.iter().any(|p| p.child.is_some()) {
            self.stop();
        }
    }
}
