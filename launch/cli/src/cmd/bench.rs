//! `d3former bench`: transport latency (`ipc`), pipeline vs in-process throughput
//! (`pipeline`), growth with the scan size (`scale`), resources over a long stream (`soak`),
//! the learned path's time and FLOPs per step (`model`).

use std::path::PathBuf;

use clap::Subcommand;

use d3former_pipeline::bench::{ipc, link, overload, pipeline, soak};
use d3former_pipeline::{Mode, PipelineConfig};

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub what: BenchWhat,
}

#[derive(Subcommand, Debug)]
pub enum BenchWhat {
    /// Round-trip latency for 4 KB, 1 MB and 16 MB through iceoryx2 (event wake-ups) and a
    /// Unix socket; with `--link zenoh`, the Zenoh link between hosts beside iceoryx2.
    Ipc {
        /// Round trips per size (a tenth of it for 16 MB, at least 20).
        #[arg(long, default_value_t = 1000)]
        iters: usize,
        /// `zenoh`: also the link that carries channels between hosts (TCP over loopback),
        /// round trip and one-way stream, beside local iceoryx2.
        #[arg(long, value_parser = ["zenoh"])]
        link: Option<String>,
    },
    /// The same stream of pairs (consecutive scans) through the pipeline and in-process.
    Pipeline {
        /// Pairs in the stream.
        #[arg(long, default_value_t = 50)]
        pairs: usize,
        /// Pipeline TOML (replicas, window, ...); the built-in pipeline when left out.
        #[arg(long)]
        config: Option<PathBuf>,
        /// A folder of scans to use (sorted by name); default: a generated indoor scene,
        /// cached in the temp dir.
        #[arg(long)]
        scans: Option<PathBuf>,
        /// Seed of the generated scene (ignored with --scans).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// RANSAC iterations (overrides the TOML).
        #[arg(long)]
        ransac_iters: Option<usize>,
        /// Replicas of the describe stage (overrides the TOML).
        #[arg(long)]
        describe_replicas: Option<usize>,
        /// Also time `register` per pair (every cloud described for both of its pairs).
        #[arg(long)]
        per_pair: bool,
        /// Repeat sequential + pipeline this many times, alternating which goes first (ratio
        /// per round and its median: on a machine shared with other work each round compares
        /// runs made close in time).
        #[arg(long, default_value_t = 1)]
        rounds: usize,
        /// Where results, trace and the generated scans go (default: temp dir).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// A long stream of small clouds through the FPFH pipeline: RSS, open files and
    /// /dev/shm use sampled every second, printed every `--every` pairs.
    Soak {
        /// Pairs in the stream.
        #[arg(long, default_value_t = 10_000)]
        pairs: usize,
        /// Print a row every this many pairs.
        #[arg(long, default_value_t = 1000)]
        every: usize,
        #[command(flatten)]
        stream: StreamArgs,
    },
    /// The FPFH pipeline fed faster than it can go (small clouds replayed at --rate-hz):
    /// memory and /dev/shm sampled every second, stale frames dropped (live) or held back
    /// (lossless).
    Overload {
        /// Pairs offered per second.
        #[arg(long, default_value_t = 350.0)]
        rate_hz: f64,
        /// Seconds of input (rate_hz * seconds pairs).
        #[arg(long, default_value_t = 300.0)]
        seconds: f64,
        /// live: stale frames dropped (latest wins); lossless: the source is held back.
        #[arg(long, value_enum, default_value_t = Mode::Live)]
        mode: Mode,
        /// Print a row every this many seconds.
        #[arg(long, default_value_t = 30)]
        every_s: usize,
        #[command(flatten)]
        stream: StreamArgs,
    },
    /// Registration of one pair under a fixed sweep of 24 source rotations covering SO(3)
    /// (6 axes incl. horizontal ones x 45/90/135/180 deg), both methods.
    Rotation(super::bench_rotation::RotationArgs),
    /// Per-stage time, fitted growth exponent and peak RSS of one pair tiled k = 1, 2, 4, 8 times.
    Scale(super::bench_scale::ScaleArgs),
    /// Where the learned path's time goes: per stage and sub-step (pyramid, each KPConv
    /// block, FEDL's layers and position scores, RKDL's matching and Sinkhorn, pose) the
    /// time, the FLOPs counted, GFLOP/s and the share of the matmul peak of the same run.
    Model(super::bench_model::ModelArgs),
    /// One tiled registration of `bench scale` (started by it).
    #[command(hide = true)]
    ScaleRun(super::bench_scale::ScaleRunArgs),
    /// The echo end of `bench ipc --link zenoh` (started by it).
    #[command(hide = true)]
    LinkEcho {
        #[arg(long)]
        id: String,
        #[arg(long)]
        connect: String,
    },
    /// The echo end of `bench ipc` (started by it).
    #[command(hide = true)]
    IpcEcho {
        /// Pipeline id of the bench's iceoryx2 services.
        #[arg(long)]
        pipeline: String,
        /// The bench's Unix socket.
        #[arg(long)]
        socket: PathBuf,
    },
}

/// What `bench soak` and `bench overload` share: the small clouds, RANSAC, where to work.
#[derive(clap::Args, Debug)]
pub struct StreamArgs {
    /// Distinct small clouds the frames cycle over.
    #[arg(long, default_value_t = 20)]
    clouds: usize,
    /// RANSAC iterations per pair.
    #[arg(long, default_value_t = 1000)]
    ransac_iters: usize,
    /// Scratch folder (small clouds are made once and reused; default: temp dir).
    #[arg(long)]
    dir: Option<PathBuf>,
    /// Also write the report (every sample) as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

impl StreamArgs {
    fn config(&self) -> PipelineConfig {
        PipelineConfig {
            ransac_iters: self.ransac_iters,
            ..PipelineConfig::default()
        }
    }

    fn dir(&self) -> PathBuf {
        self.dir
            .clone()
            .unwrap_or_else(|| std::env::temp_dir().join("d3former-bench-soak"))
    }

    fn write_json(&self, report: &impl serde::Serialize) -> anyhow::Result<()> {
        if let Some(path) = &self.json {
            std::fs::write(path, serde_json::to_string_pretty(report)?)?;
        }
        Ok(())
    }
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    match args.what {
        BenchWhat::Ipc { iters, link } => {
            let exe = std::env::current_exe()?;
            let rows = ipc::run_bench(&exe, iters.max(1))?;
            print!("{}", ipc::format_table(&rows));
            if link.is_some() {
                let zenoh = link::run_bench(&exe, iters.max(1))?;
                print!("\n{}", ipc::format_link_table(&rows, &zenoh));
            }
            Ok(())
        }
        BenchWhat::LinkEcho { id, connect } => link::run_echo(&id, &connect),
        BenchWhat::Pipeline {
            pairs,
            config,
            scans,
            seed,
            ransac_iters,
            describe_replicas,
            per_pair,
            rounds,
            out,
        } => {
            anyhow::ensure!(pairs >= 1, "--pairs must be at least 1");
            let mut config = match &config {
                Some(path) => PipelineConfig::read(path)?,
                None => PipelineConfig::default(),
            };
            if let Some(n) = ransac_iters {
                config.ransac_iters = n;
            }
            if let Some(n) = describe_replicas {
                config.stages.entry("describe".into()).or_default().replicas = n.max(1);
            }
            let out = out.unwrap_or_else(|| {
                std::env::temp_dir().join(format!("d3former-bench-pipeline-{}", std::process::id()))
            });
            let scans = match scans {
                Some(dir) => dir,
                None => {
                    let cache = std::env::temp_dir()
                        .join(format!("d3former-bench-scans-s{seed}-n{}", pairs + 1));
                    pipeline::synthetic_scans(&cache, pairs + 1, seed)?
                }
            };
            let mut req = pipeline::BenchRequest {
                scans,
                config,
                out,
                per_pair_baseline: per_pair,
                pipeline_first: false,
            };
            let mut ratios = Vec::new();
            for round in 1..=rounds.max(1) {
                // Even rounds run the pipeline first (ABAB.. order against drifting load).
                req.pipeline_first = round % 2 == 0;
                let report = pipeline::run(&req, pairs)?;
                println!("== round {round} of {}", rounds.max(1));
                print!("{}", pipeline::format_report(&report));
                ratios.push(report.sequential.wall_s / report.pipeline_wall_s.max(1e-9));
            }
            if ratios.len() > 1 {
                let shown: Vec<String> = ratios.iter().map(|r| format!("{r:.2}")).collect();
                let median = super::bench_model::median(ratios);
                println!(
                    "ratio pipeline / sequential per round: {}; median {median:.2}",
                    shown.join(", ")
                );
            }
            Ok(())
        }
        BenchWhat::Soak {
            pairs,
            every,
            stream,
        } => {
            let req = soak::SoakRequest {
                pairs,
                dir: stream.dir(),
                config: stream.config(),
                clouds: stream.clouds,
                sample_every: std::time::Duration::from_secs(1),
            };
            let report = soak::run(&req)?;
            print!("{}", soak::format_report(&report, every));
            stream.write_json(&report)
        }
        BenchWhat::Overload {
            rate_hz,
            seconds,
            mode,
            every_s,
            stream,
        } => {
            let req = overload::OverloadRequest {
                rate_hz,
                seconds,
                mode,
                dir: stream.dir(),
                config: stream.config(),
                clouds: stream.clouds,
            };
            let report = overload::run(&req)?;
            print!("{}", overload::format_report(&report, every_s));
            stream.write_json(&report)
        }
        BenchWhat::Rotation(r) => super::bench_rotation::run(r),
        BenchWhat::Scale(a) => super::bench_scale::run(a),
        BenchWhat::Model(a) => super::bench_model::run(a),
        BenchWhat::ScaleRun(a) => super::bench_scale::run_one(a),
        BenchWhat::IpcEcho { pipeline, socket } => ipc::run_echo(&pipeline, &socket),
    }
}
