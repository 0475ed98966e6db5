//! `d3former launch`: the multi-process pipeline over iceoryx2.

use std::path::PathBuf;

use crate::choices::EstimatorArg;
use d3former_model::Method;
use d3former_pipeline::{
    launch, logging_is_quiet, InputOptions, LaunchRequest, Mode, Outcome, PipelineConfig,
    EXAMPLE_TOML,
};

const AFTER_HELP: &str = "The pipeline TOML (every key optional; these are the defaults):";

#[derive(clap::Args, Debug)]
#[command(after_long_help = format!("{AFTER_HELP}\n\n{EXAMPLE_TOML}"))]
pub struct LaunchArgs {
    /// Pipeline TOML: method, estimator, window, QoS and per-stage replicas / threads /
    /// restart policy (`d3former launch --help` lists every key); the built-in pipeline
    /// when left out.
    pub pipeline: Option<PathBuf>,
    /// A 3DMatch root or scene, a KITTI root, a pair folder, a folder of scans (natural
    /// order: scan_2 before scan_10), or an .mcap file (foxglove.PointCloud in protobuf or
    /// JSON, ROS 2 sensor_msgs/msg/PointCloud2 in CDR).
    #[arg(long)]
    pub input: PathBuf,
    /// MCAP input: read only this topic (repeat for several; default: every point-cloud topic).
    #[arg(long = "topic", value_name = "TOPIC")]
    pub topics: Vec<String>,
    /// A folder (gets results.jsonl; a scan stream also poses_kitti.txt and poses_tum.txt) or
    /// an .mcap file (FrameTransforms + results; results.jsonl as the same stem .jsonl).
    #[arg(long)]
    pub output: PathBuf,
    /// MCAP output: also write the target and the aligned source of each pair as
    /// foxglove.PointCloud.
    #[arg(long)]
    pub clouds: bool,
    /// A NaN / infinite point is an error (exit 2) instead of being dropped and counted.
    #[arg(long)]
    pub strict: bool,
    /// Overwrite the results of an earlier run in --output.
    #[arg(long)]
    pub force: bool,
    /// lossless: every pair gets a result, producers wait for slow stages; live: a stream
    /// (e.g. from a sensor) where stages drop the oldest message instead of waiting.
    #[arg(long, value_enum, default_value_t = Mode::Lossless)]
    pub mode: Mode,
    /// Chrome trace JSON (open in Perfetto).
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Replay the input at most this many pairs per second, as a sensor would (overrides
    /// the TOML's `rate_hz`; default: as fast as the mode allows).
    #[arg(long)]
    pub rate_hz: Option<f64>,
    /// Correspondence front end (overrides the TOML's `method`).
    #[arg(long, value_enum)]
    pub method: Option<Method>,
    /// Pose estimator (overrides the TOML's `estimator`).
    #[arg(long, value_enum)]
    pub estimator: Option<EstimatorArg>,
    /// RANSAC iterations (overrides the TOML's `ransac_iters`, default 50000).
    #[arg(long)]
    pub ransac_iters: Option<usize>,
    /// Learned path: weights for every model stage (overrides the TOML's `model`; default:
    /// the embedded model).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Learned path: preset name or config TOML (overrides the TOML's `preset`).
    #[arg(long)]
    pub preset: Option<String>,
    /// Learned path: RKDL's sampling plan (overrides the TOML's `samples`).
    #[arg(long)]
    pub samples: Option<usize>,
    /// KITTI split (`pairs_<split>.txt`).
    #[arg(long, default_value = "test")]
    pub split: String,
    /// No progress bar (it is only drawn when stderr is a terminal anyway).
    #[arg(long)]
    pub no_progress: bool,
    /// Zenoh endpoint the launcher accepts nodes on, for stages placed on other hosts
    /// (replaces the TOML's `[link] listen`; repeat for several).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Zenoh endpoint of a node to connect to (replaces the TOML's `[link] connect`).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
}

pub fn run(args: LaunchArgs) -> anyhow::Result<()> {
    let mut config = match &args.pipeline {
        Some(path) => PipelineConfig::read(path)?,
        None => PipelineConfig::default(),
    };
    if let Some(m) = args.method {
        config.method = m;
    }
    if let Some(e) = args.estimator {
        config.estimator = e.into();
    }
    if let Some(n) = args.ransac_iters {
        anyhow::ensure!(n > 0, "--ransac-iters must be at least 1");
        config.ransac_iters = n;
    }
    if let Some(m) = args.model {
        config.model = Some(m.to_string_lossy().into_owned());
    }
    if let Some(r) = args.rate_hz {
        anyhow::ensure!(
            r > 0.0 && r.is_finite(),
            "--rate-hz must be a positive number"
        );
        config.rate_hz = Some(r);
    }
    if let Some(p) = args.preset {
        config.preset = Some(p);
    }
    if !args.listen.is_empty() {
        config.link.listen = args.listen;
    }
    if !args.connect.is_empty() {
        config.link.connect = args.connect;
    }
    if let Some(n) = args.samples {
        // The pipeline samples inside RKDL; FPFH's subset (`register --samples`) has no stage.
        anyhow::ensure!(
            config.method == Method::Learned,
            "--samples needs --method learned in the pipeline (for FPFH, `register --samples` and `eval --samples` \
             take a random subset of the correspondences)"
        );
        anyhow::ensure!(n > 0, "--samples must be at least 1");
        config.samples = n;
    }
    let req = LaunchRequest {
        config,
        input: args.input,
        output: args.output,
        mode: args.mode,
        trace: args.trace,
        kitti_split: args.split,
        inputs: InputOptions {
            topics: args.topics,
            strict: args.strict,
            mcap_clouds: args.clouds,
        },
        force: args.force,
        progress: !args.no_progress && !logging_is_quiet(),
    };
    let report = launch(&req)?;
    tracing::info!("results in {}", report.results_path.display());
    if !report.links.is_empty() {
        eprintln!("[launch] links of this host (Zenoh):");
        eprintln!(
            "  {:<28} {:>8} {:>10} {:>14}",
            "link", "frames", "MB", "latency ms"
        );
        for l in &report.links {
            let latency = l.latency_ms.map_or("-".to_string(), |l| format!("{l:.2}"));
            eprintln!(
                "  {:<28} {:>8} {:>10.2} {latency:>14}",
                l.what,
                l.frames,
                l.bytes as f64 / 1e6
            );
        }
    }
    match report.outcome {
        Outcome::Finished => Ok(()),
        Outcome::Interrupted => {
            anyhow::bail!("interrupted: every stage stopped, shared memory removed")
        }
    }
}
