//! What every stage process shares: the run spec, its node, its inbox, readiness.

use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use d3former_msg::{
    now_ns, Heartbeat, Inbox, IpcNode, MsgHeader, StageId, StageTime, TensorPublisher,
    TensorSubscriber, Wake, ROLE_PAIR,
};

use d3former_model::Registrar;

use super::dag::qos_for;
use super::spec::RunSpec;

/// How long a stage blocks before it re-checks for a stop request (and beats).
pub const POLL: Duration = Duration::from_millis(200);

/// The environment variable that gives a stage process its heartbeat slot (the supervisor
/// sets it; a stage started by hand has none and does not beat).
pub const HEARTBEAT_SLOT_ENV: &str = "D3FORMER_HEARTBEAT_SLOT";
/// The environment variable naming the file a stage writes once its ports exist (for stage
/// programs swapped in with `command`, which cannot derive it from the run spec).
pub const READY_FILE_ENV: &str = "D3FORMER_READY_FILE";

pub struct StageCtx {
    pub spec: RunSpec,
    pub stage: StageId,
    pub replica: usize,
    pub replicas: usize,
    pub node: IpcNode,
    pub inbox: Inbox,
    heartbeat: Option<Heartbeat>,
}

impl StageCtx {
    pub fn new(
        spec_path: &Path,
        stage: StageId,
        replica: usize,
        replicas: usize,
    ) -> anyhow::Result<Self> {
        quiet_iceoryx();
        let spec = RunSpec::read(spec_path)?;
        let node = IpcNode::new(&spec.pipeline_id, &format!("{}-{replica}", stage.name()))?;
        let heartbeat = match std::env::var(HEARTBEAT_SLOT_ENV) {
            Ok(v) => {
                let slot = v
                    .parse()
                    .with_context(|| format!("{HEARTBEAT_SLOT_ENV}={v:?}: not a slot number"))?;
                Some(node.heartbeat(slot)?)
            }
            Err(_) => None,
        };
        Ok(StageCtx {
            heartbeat,
            spec,
            stage,
            replica,
            replicas: replicas.max(1),
            node,
            inbox: Inbox::new()?,
        })
    }

    pub fn publisher(&self, channel: &str) -> anyhow::Result<TensorPublisher> {
        Ok(self
            .node
            .publisher(channel, &qos_for(channel, self.spec.qos()))?)
    }

    pub fn subscriber(&self, channel: &str) -> anyhow::Result<TensorSubscriber> {
        Ok(self
            .node
            .subscriber(channel, &qos_for(channel, self.spec.qos()))?)
    }

    /// The registrar of the run's options (for the learned method it loads the model).
    pub fn registrar(&self) -> anyhow::Result<Registrar> {
        let (opts, scene) = self.spec.register_options()?;
        Registrar::new(&opts, scene)
    }

    /// Tells the supervisor this process's ports exist.
    pub fn ready(&self) -> anyhow::Result<()> {
        tracing::debug!(pipeline = %self.spec.pipeline_id, pid = std::process::id(), "ready");
        let path = self.spec.ready_path(self.stage.name(), self.replica);
        std::fs::write(&path, std::process::id().to_string())
            .with_context(|| format!("write {}", path.display()))?;
        self.beat();
        Ok(())
    }

    /// Blocks for input; `false` on a stop request. Beats before and after the wait: the
    /// gap between beats is the work done since the last wait (plus at most [`POLL`]).
    pub fn wait(&self, inputs: &[&TensorSubscriber]) -> anyhow::Result<bool> {
        self.beat();
        let wake = self.inbox.wait(inputs, POLL)?;
        self.beat();
        Ok(wake == Wake::Ready && !self.node.stop_requested())
    }

    /// One heartbeat to the supervisor's watchdog (nothing when not supervised).
    pub fn beat(&self) {
        if let Some(h) = &self.heartbeat {
            h.beat();
        }
    }

    /// A timing entry for this stage that starts now.
    pub fn time(&self, role: u16) -> StageTime {
        StageTime {
            stage: self.stage as u32,
            role,
            replica: self.replica as u16,
            t_in_ns: now_ns(),
            t_out_ns: 0,
        }
    }

    pub fn pair_time(&self) -> StageTime {
        self.time(ROLE_PAIR)
    }

    /// A warning of this stage (a JSON log line; the stage and replica are in its span).
    pub fn log(&self, what: impl std::fmt::Display) {
        tracing::warn!("{what}");
    }
}

/// A short description of the ids of a message for logs and error records.
pub fn ids(h: &MsgHeader) -> String {
    let show = |v: u64| {
        if v == u64::MAX {
            "-".to_string()
        } else {
            v.to_string()
        }
    };
    format!("pair {} cloud {}", show(h.pair_id), show(h.cloud_id))
}

/// iceoryx2 logs warnings such as "lost chunk" when a publisher exits right after its last
/// send (the sink does); the pipeline reports what matters itself, so only errors remain.
pub fn quiet_iceoryx() {
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
}

/// An error a restart cannot mend (the run's output cannot be written): the stage exits
/// with [`FATAL_EXIT`] after writing the message to its fatal file, and the supervisor ends
/// the run with that message instead of restarting.
#[derive(Debug, thiserror::Error)]
#[error("{0:#}")]
pub struct Fatal(pub anyhow::Error);

/// Marks an error as [`Fatal`].
pub fn fatal(e: impl Into<anyhow::Error>) -> anyhow::Error {
    anyhow::Error::new(Fatal(e.into()))
}

/// The exit code of a stage that hit a [`Fatal`] error.
pub const FATAL_EXIT: i32 = 3;

/// Where stage `stage` replica `replica` of the run in `run_dir` leaves its fatal error.
pub fn fatal_path(run_dir: &Path, stage: &str, replica: usize) -> std::path::PathBuf {
    run_dir.join(format!("fatal.{stage}.{replica}"))
}
