//! What every process of one pipeline run reads: the plan (clouds and pairs), the
//! registration options, the QoS and where outputs go. The launcher writes it as JSON into
//! the run directory; each stage process gets its path.

use std::path::{Path, PathBuf};

use anyhow::Context;
use d3former_msg::Qos;
use serde::{Deserialize, Serialize};

use d3former_model::{RegisterOptions, Scene};

/// Where one cloud comes from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CloudSource {
    /// A scan file any reader of `d3former_common::io::read_cloud` understands.
    File(PathBuf),
    /// Message `index` (0-based, in log-time order) of the point-cloud messages of `topics`
    /// (all point-cloud topics when empty) of an MCAP file.
    Mcap {
        path: PathBuf,
        index: usize,
        #[serde(default)]
        topics: Vec<String>,
    },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CloudRef {
    /// Fragment or frame id written to `results.jsonl`.
    pub name: String,
    pub source: CloudSource,
    /// When the scan was taken (ns since the Unix epoch), where the input says so (MCAP
    /// messages); output MCAP transforms and TUM poses use it.
    #[serde(default)]
    pub stamp_ns: Option<u64>,
}

/// One pair to register: indices into [`Plan::clouds`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PairRef {
    pub scene: String,
    pub target: usize,
    pub source: usize,
}

/// Every cloud and pair of a run, in order.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub clouds: Vec<CloudRef>,
    pub pairs: Vec<PairRef>,
    /// A scan stream (a folder of scans, an MCAP file): pair `i` is clouds `i -> i + 1`, and
    /// the run also writes the accumulated trajectory.
    #[serde(default)]
    pub stream: bool,
    /// Clouds with NaN / infinite points are errors (`--strict`) instead of losing those points.
    #[serde(default)]
    pub strict: bool,
}

/// How `--input` is read (MCAP topics, NaN points) and what the MCAP output holds.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct InputOptions {
    /// MCAP input: the topics to read (`--topic`, repeated); all point-cloud topics when empty.
    pub topics: Vec<String>,
    /// `--strict`: a NaN / infinite point is an error, as before (default: dropped, counted).
    pub strict: bool,
    /// `--clouds`: the output MCAP also gets the target and aligned source clouds.
    pub mcap_clouds: bool,
}

impl Plan {
    /// How many pairs use cloud `cloud` among the pairs `pending` says are not finished.
    pub fn uses(&self, cloud: usize, pending: impl Fn(usize) -> bool) -> u32 {
        self.pairs
            .iter()
            .enumerate()
            .filter(|(i, p)| pending(*i) && (p.target == cloud || p.source == cloud))
            .count() as u32
    }
}

/// `lossless`: backpressure, every pair gets a result. `live`: latest wins.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    Lossless,
    Live,
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Lossless => "lossless",
            Mode::Live => "live",
        }
    }
}

/// Everything a stage process needs.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunSpec {
    pub pipeline_id: String,
    pub run_dir: PathBuf,
    pub plan: Plan,
    /// How every pair is registered: `register`'s options with the scene fixed for the run
    /// (detected from the first pair unless given); no rotation search.
    pub options: RegisterOptions,
    pub mode: Mode,
    /// Pairs the source keeps in flight (lossless).
    pub window: usize,
    pub qos: Qos,
    pub results_path: PathBuf,
    pub mcap_path: Option<PathBuf>,
    /// The output MCAP also gets the clouds (`--clouds`).
    #[serde(default)]
    pub mcap_clouds: bool,
    pub trace_path: Option<PathBuf>,
    /// Where the sink writes its machine-readable profile.
    pub summary_path: PathBuf,
    /// The pipeline config as the launcher resolved it (MCAP metadata).
    pub config_json: String,
    /// Live mode: the sink stops after this long without a result (before the first result:
    /// at least 60 s).
    pub live_idle_ms: u64,
    /// The source announces at most this many pairs per second (a sensor's rate); `None`:
    /// as fast as the mode allows.
    #[serde(default)]
    pub rate_hz: Option<f64>,
}

impl RunSpec {
    /// The run's registration options and its scene (the launcher always fixes it).
    pub fn register_options(&self) -> anyhow::Result<(RegisterOptions, Scene)> {
        let scene = self
            .options
            .scene
            .context("the run spec fixes no scene (written by another version?)")?;
        Ok((self.options.clone(), scene))
    }

    pub fn qos(&self) -> Qos {
        Qos {
            lossless: self.mode == Mode::Lossless,
            ..self.qos
        }
    }

    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        let text = serde_json::to_string_pretty(self)?;
        std::fs::write(path, text).with_context(|| format!("write {}", path.display()))
    }

    pub fn read(path: &Path) -> anyhow::Result<RunSpec> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("read {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("parse {}", path.display()))
    }

    /// The file a stage process creates once its ports exist.
    pub fn ready_path(&self, stage: &str, replica: usize) -> PathBuf {
        self.run_dir.join(format!("ready.{stage}.{replica}"))
    }
}
