//! Starts the stage processes, restarts them by policy, and stops them.
//!
//! Start: every consumer first, each until its ready file appears, the source last (so no
//! message is published before its subscribers exist). Run: polls the children; a child
//! that dies is restarted per its [`Restart`] policy with exponential backoff, after the
//! dead node's iceoryx2 resources are cleaned (a dead subscriber would otherwise block a
//! lossless publisher, DESIGN §15) and then the source is told to re-send every unfinished
//! pair. A watchdog re-sends too when no result came for `watchdog_ms`. Stop: SIGTERM, then
//! SIGKILL after a grace period, then dead-node cleanup.
//!
//! While it runs, the supervisor keeps `<results stem>.pids.json` beside `results.jsonl`
//! up to date ([`pids_path`]): the pipeline id, the run spec and the pid of every stage
//! process, rewritten on every (re)start, so tools and tests can find the processes.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use d3former_common::msg::{IpcNode, MsgHeader, MsgKind, StageId, TensorPublisher};

use super::codec::{send_empty, Envelope};
use super::config::{PipelineConfig, Restart, StageConfig};
use super::dag::{qos_for, CONTROL};
use super::results::finished_pairs;
use super::spec::RunSpec;
use crate::progress::PairsBar;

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
}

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
    procs: Vec<Proc>,
    watchdog: Duration,
    /// Restarts done so far (all stages).
    pub restarts: u32,
    pids_path: PathBuf,
    /// Pairs done / total on stderr (only drawn on a terminal).
    bar: Option<PairsBar>,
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
    pub fn new(
        spec: RunSpec,
        spec_path: &Path,
        cfg: &PipelineConfig,
        stages: &[StageId],
    ) -> anyhow::Result<Self> {
        super::stage_ctx::quiet_iceoryx();
        let node = IpcNode::new(&spec.pipeline_id, "supervisor")?;
        let control = node.publisher(CONTROL, &qos_for(CONTROL, spec.qos()))?;
        let mut procs = Vec::new();
        for &stage in stages {
            let sc = cfg.stage(stage.name());
            let replicable = matches!(
                stage,
                StageId::Describe | StageId::Backbone | StageId::Match
            );
            let replicas = if replicable { sc.replicas.max(1) } else { 1 };
            for replica in 0..replicas {
                procs.push(Proc {
                    stage,
                    replica,
                    replicas,
                    cfg: sc.clone(),
                    child: None,
                    restarts: 0,
                    finished: false,
                });
            }
        }
        Ok(Supervisor {
            spec_path: spec_path.to_path_buf(),
            exe: own_binary()?,
            node,
            control,
            procs,
            watchdog: Duration::from_millis(cfg.watchdog_ms.max(1000)),
            restarts: 0,
            pids_path: pids_path(&spec.results_path),
            spec,
            bar: None,
        })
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
        for i in others.into_iter().chain(sources) {
            if let Err(e) = self.spawn(i) {
                self.stop();
                return Err(e);
            }
        }
        Ok(())
    }

    fn resend(&self) -> anyhow::Result<()> {
        let base = MsgHeader::default();
        let env = Envelope {
            base: &base,
            kind: MsgKind::Resend,
            sender: StageId::Supervisor,
            time: None,
        };
        Ok(send_empty(&self.control, env)?)
    }

    /// Supervises until the sink finishes or a stop signal arrives.
    pub fn run(&mut self) -> anyhow::Result<Outcome> {
        let mut last_count = finished_pairs(&self.spec.results_path).len();
        let mut last_progress = Instant::now();
        loop {
            if self.node.stop_requested() {
                self.stop();
                return Ok(Outcome::Interrupted);
            }
            for i in 0..self.procs.len() {
                let Some(status) = self.procs[i]
                    .child
                    .as_mut()
                    .and_then(|c| c.try_wait().ok().flatten())
                else {
                    continue;
                };
                self.procs[i].child = None;
                if let Err(e) = self.on_exit(i, status) {
                    self.stop();
                    return Err(e);
                }
                if self.procs[i].stage == StageId::Sink && self.procs[i].finished {
                    self.stop();
                    return Ok(Outcome::Finished);
                }
            }
            let count = finished_pairs(&self.spec.results_path).len();
            if let Some(bar) = &self.bar {
                bar.set_done(count);
            }
            if count != last_count {
                (last_count, last_progress) = (count, Instant::now());
            } else if last_progress.elapsed() > self.watchdog {
                tracing::warn!(
                    "no result for {:?}: re-sending unfinished pairs",
                    self.watchdog
                );
                self.resend()?;
                last_progress = Instant::now();
            }
            std::thread::sleep(TICK);
        }
    }

    fn on_exit(&mut self, i: usize, status: ExitStatus) -> anyhow::Result<()> {
        let p = &mut self.procs[i];
        let name = format!("{} #{}", p.stage.name(), p.replica);
        let restart = match p.cfg.restart {
            Restart::Never => false,
            Restart::OnFailure => !status.success(),
            Restart::Always => {
                !status.success() || !matches!(p.stage, StageId::Sink | StageId::Source)
            }
        };
        if status.success() && !restart {
            p.finished = true;
            return Ok(());
        }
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
    }

    /// Pid of the first live process of `stage` (for tests and tools).
    pub fn pid_of(&self, stage: StageId) -> Option<u32> {
        self.procs
            .iter()
            .find(|p| p.stage == stage)
            .and_then(|p| p.child.as_ref().map(|c| c.id()))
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
