//! The pipeline TOML. Everything has a default, so an empty file (or none) is the built-in
//! pipeline; [`EXAMPLE_TOML`] lists every key (`d3former launch --help` prints it).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context;
use d3former_fpfh::NnMode;
use d3former_msg::Qos;
use d3former_pose::Estimator;
use serde::{Deserialize, Serialize};

use super::link::Endpoints;
use d3former_model::Method;

/// Every key of the pipeline TOML with its default (commented-out keys have none). Shown
/// by `d3former launch --help`; a unit test parses it, so it cannot go stale.
pub const EXAMPLE_TOML: &str = r#"method = "fpfh"          # or "learned"
# model = "weights.safetensors"   # learned: every model stage's weights (default: embedded)
# preset = "indoor-small"         # learned: preset name or config TOML
samples = 5000           # learned: RKDL's sampling plan
# max_superpoints = 1024  # learned: superpoint budget per cloud (default: the preset's)
fpfh_nn = "auto"         # FPFH nearest neighbours: auto | exact | approx
estimator = "ransac"     # svd | lgr | ransac
ransac_iters = 50000
seed = 0
scene = "auto"           # auto (from the first pair) | indoor | outdoor
# voxel_size_m = 0.05
window = 4               # pairs in flight (lossless)
watchdog_ms = 60000      # re-send unfinished pairs after this long without a result
max_resends = 3          # ... this many times in a row; then the run fails, each unfinished pair an error line
live_idle_ms = 3000        # live: the run ends this long after the last result (60 s before the first)
# rate_hz = 10.0         # the source replays at most this many pairs per second (a sensor's rate)
host = "local"           # this (the launcher's) host's name; the source and sink run here
node_timeout_ms = 60000  # a remote node that is gone this long ends the run (its pairs get error lines)
[link]                   # Zenoh endpoints of the launcher, for stages placed on other hosts
listen = []              # e.g. ["tcp/10.0.0.1:7447"]; nodes connect here
connect = []             # or: the launcher connects to the nodes' endpoints
[qos]
buffer = 8
initial_max_bytes = 65536
[stages.describe]        # any stage: source, describe, match, pose, sink, backbone, fedl, rkdl
replicas = 1             # describe, backbone (by cloud id), match and fedl (by pair id) only
# command = ["/path/to/other-binary", "stage", "describe"]   # replaces the process; it gets
#   D3FORMER_READY_FILE (write it once the ports exist) and D3FORMER_HEARTBEAT_SLOT (beat on it)
# preset = "3dmatch"     # model stages: passed as --preset
# model = "weights.safetensors"   # model stages: passed as --model
threads = 1              # worker threads of the process (RAYON_NUM_THREADS); default: all cores
restart = "on-failure"   # never | on-failure | always
max_restarts = 3
backoff_ms = 200
hang_ms = 120000         # no heartbeat for this long (or 4x the longest gap seen): killed, restarted
# host = "b"             # run this stage on the `d3former node --name b` host (over Zenoh)
# hosts = ["b", "c"]     # ... or spread its replicas: replica r on hosts[r % len]
"#;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Restart {
    Never,
    OnFailure,
    Always,
}

/// Per-stage settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StageConfig {
    pub replicas: usize,
    /// Program and leading arguments; the supervisor appends `--pipeline ID --run SPEC
    /// --replica R --replicas N`. Empty: `d3former stage <name>`.
    pub command: Vec<String>,
    pub preset: Option<String>,
    pub model: Option<String>,
    /// Worker threads of the stage process (its rayon pool); `None`: one per core.
    pub threads: Option<usize>,
    pub restart: Restart,
    pub max_restarts: u32,
    pub backoff_ms: u64,
    /// Watchdog: a stage that sends no heartbeat for `max(hang_ms, 4 x the longest gap
    /// between its beats so far)` is taken for hung, killed and restarted by its policy.
    pub hang_ms: u64,
    /// The host that runs this stage (a `d3former node --name HOST`); `None`: the launcher's.
    pub host: Option<String>,
    /// Hosts its replicas are spread over (replica `r` on `hosts[r % len]`).
    pub hosts: Vec<String>,
}

impl Default for StageConfig {
    fn default() -> Self {
        StageConfig {
            replicas: 1,
            command: Vec::new(),
            preset: None,
            model: None,
            threads: None,
            restart: Restart::OnFailure,
            max_restarts: 3,
            backoff_ms: 200,
            hang_ms: 120_000,
            host: None,
            hosts: Vec::new(),
        }
    }
}

/// The run's scene: detected from the first pair's clouds (`auto`), or given.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SceneChoice {
    #[default]
    Auto,
    Indoor,
    Outdoor,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineConfig {
    pub method: Method,
    pub estimator: Estimator,
    pub ransac_iters: usize,
    pub seed: u64,
    pub scene: SceneChoice,
    pub voxel_size_m: Option<f32>,
    /// Learned path: weights for every model stage (a stage's own `model` overrides it).
    pub model: Option<String>,
    /// Learned path: preset name or config TOML (a stage's own `preset` overrides it).
    pub preset: Option<String>,
    /// Learned path: RKDL's sampling plan.
    pub samples: usize,
    /// Learned path: superpoint budget per cloud (`None`: the preset's).
    pub max_superpoints: Option<usize>,
    /// FPFH path: `auto`, `exact` or `approx` nearest neighbours.
    pub fpfh_nn: NnMode,
    pub window: usize,
    pub watchdog_ms: u64,
    /// Watchdog re-sends in a row without a new result before the run gives up.
    pub max_resends: u32,
    pub live_idle_ms: u64,
    /// Pairs per second the source replays at most (`None`: as fast as the mode allows).
    pub rate_hz: Option<f64>,
    pub qos: Qos,
    /// This host's name in the placement (the launcher's; the source and sink run here).
    pub host: String,
    /// A remote node that is gone this long ends the run.
    pub node_timeout_ms: u64,
    /// The launcher's Zenoh endpoints (used when a stage is placed on another host).
    pub link: Endpoints,
    pub stages: BTreeMap<String, StageConfig>,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            method: Method::Fpfh,
            estimator: Estimator::Ransac,
            ransac_iters: 50_000,
            seed: 0,
            scene: SceneChoice::Auto,
            voxel_size_m: None,
            model: None,
            preset: None,
            samples: 5000,
            max_superpoints: None,
            fpfh_nn: NnMode::Auto,
            window: 4,
            watchdog_ms: 60_000,
            max_resends: 3,
            live_idle_ms: 3_000,
            rate_hz: None,
            qos: Qos {
                buffer: 8,
                ..Qos::default()
            },
            host: "local".into(),
            node_timeout_ms: 60_000,
            link: Endpoints::default(),
            stages: BTreeMap::new(),
        }
    }
}

impl PipelineConfig {
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("read {}", path.display()))?;
        toml::from_str(&text).with_context(|| format!("parse pipeline config {}", path.display()))
    }

    pub fn stage(&self, name: &str) -> StageConfig {
        self.stages.get(name).cloned().unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_overrides_stage_command_replicas_and_qos() {
        let cfg: PipelineConfig = toml::from_str(
            "method = \"fpfh\"\n[qos]\nbuffer = 3\n[stages.describe]\nreplicas = 2\n\
             command = [\"/bin/x\", \"stage\", \"describe\"]\nrestart = \"always\"\n",
        )
        .unwrap();
        assert_eq!(cfg.qos.buffer, 3);
        assert_eq!(cfg.stage("describe").replicas, 2);
        assert_eq!(cfg.stage("describe").restart, Restart::Always);
        assert_eq!(cfg.stage("pose"), StageConfig::default());
        assert!(
            toml::from_str::<PipelineConfig>("windw = 3").is_err(),
            "typos are errors"
        );
        let bad = toml::from_str::<PipelineConfig>("method = \"icp\"")
            .unwrap_err()
            .to_string();
        assert!(
            bad.contains("learned") && bad.contains("fpfh"),
            "the error lists the methods: {bad}"
        );
    }

    #[test]
    fn the_example_parses_and_its_values_are_the_defaults() {
        let cfg: PipelineConfig = toml::from_str(EXAMPLE_TOML).unwrap();
        let default = PipelineConfig::default();
        assert_eq!(
            (cfg.method, cfg.estimator, cfg.ransac_iters, cfg.window),
            (
                default.method,
                default.estimator,
                default.ransac_iters,
                default.window
            )
        );
        assert_eq!(cfg.qos, default.qos);
        let describe = cfg.stage("describe");
        assert_eq!(
            (describe.replicas, describe.threads, describe.restart),
            (1, Some(1), Restart::OnFailure)
        );
        assert_eq!(
            (describe.max_restarts, describe.backoff_ms, describe.hang_ms),
            (3, 200, StageConfig::default().hang_ms)
        );
        assert_eq!(
            (cfg.watchdog_ms, cfg.max_resends),
            (default.watchdog_ms, default.max_resends)
        );
    }
}
