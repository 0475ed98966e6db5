//! What every stage process shares: the run spec, its node, its inbox, readiness.

use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use d3former_common::msg::{
    now_ns, Inbox, IpcNode, MsgHeader, StageId, StageTime, TensorPublisher, TensorSubscriber, Wake,
    ROLE_PAIR,
};

use super::dag::qos_for;
use super::spec::RunSpec;

/// How long a stage blocks before it re-checks for a stop request.
pub const POLL: Duration = Duration::from_millis(200);

pub struct StageCtx {
    pub spec: RunSpec,
    pub stage: StageId,
    pub replica: usize,
    pub replicas: usize,
    pub node: IpcNode,
    pub inbox: Inbox,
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
        Ok(StageCtx {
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

    /// Tells the supervisor this process's ports exist.
    pub fn ready(&self) -> anyhow::Result<()> {
        tracing::debug!(pipeline = %self.spec.pipeline_id, pid = std::process::id(), "ready");
        let path = self.spec.ready_path(self.stage.name(), self.replica);
        std::fs::write(&path, std::process::id().to_string())
            .with_context(|| format!("write {}", path.display()))
    }

    /// Blocks for input; `false` on a stop request.
    pub fn wait(&self, inputs: &[&TensorSubscriber]) -> anyhow::Result<bool> {
        Ok(self.inbox.wait(inputs, POLL)? == Wake::Ready && !self.node.stop_requested())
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
