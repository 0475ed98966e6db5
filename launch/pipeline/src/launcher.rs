//! One pipeline run from start to end: plan the input, write the run spec, supervise the
//! stage processes, remove every shared-memory file afterwards.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::Context;
use d3former_msg::remove_pipeline_files;

use super::cleanup::clean_stale_pipelines;
use super::cloud_loader::CloudLoader;
use super::config::{PipelineConfig, SceneChoice};
use super::inputs::plan_for_with;
use super::placement::Placement;
use super::remote::RemoteParts;
use super::spec::{InputOptions, Mode, RunSpec};

use super::supervisor::{pids_path, Outcome, Supervisor};
use super::trace::label_link_tracks;
use super::trajectory::write_trajectory;
use d3former_model::{load_model, Method, RegisterOptions, Scene};

/// What to run.
#[derive(Clone, Debug)]
pub struct LaunchRequest {
    pub config: PipelineConfig,
    pub input: PathBuf,
    /// A folder (gets results.jsonl) or an `.mcap` file (results go to the same stem `.jsonl`).
    pub output: PathBuf,
    pub mode: Mode,
    pub trace: Option<PathBuf>,
    pub kitti_split: String,
    /// MCAP topics, the NaN policy, `--clouds`.
    pub inputs: InputOptions,
    /// Overwrite the results of an earlier run in `output` (otherwise that is an error).
    pub force: bool,
    /// Show the pairs progress bar (when stderr is a terminal).
    pub progress: bool,
}

/// How it went.
#[derive(Debug)]
pub struct LaunchReport {
    pub outcome: Outcome,
    pub pipeline_id: String,
    pub results_path: PathBuf,
    /// The sink's profile (JSON), when it finished.
    pub summary: Option<serde_json::Value>,
    pub restarts: u32,
    /// The run's registration options (scene fixed).
    pub options: RegisterOptions,
    /// The KITTI and TUM pose files of a scan stream, when written.
    pub trajectory: Option<(PathBuf, PathBuf)>,
    /// This host's link ends of a multi-host run.
    pub links: Vec<super::link::LinkReport>,
}

static RUNS: AtomicUsize = AtomicUsize::new(0);

/// The options a run registers with, and its scene: fixed for the run (in the options too),
/// detected from the first pair unless set.
pub fn pair_options(
    cfg: &PipelineConfig,
    plan: &super::spec::Plan,
) -> anyhow::Result<(RegisterOptions, Scene)> {
    let opts = RegisterOptions {
        method: cfg.method,
        estimator: cfg.estimator,
        scene: None,
        voxel_size_m: cfg.voxel_size_m,
        ransac_iters: cfg.ransac_iters,
        seed: cfg.seed,
        model: cfg
            .model
            .as_ref()
            .map(|m| absolute(Path::new(m)))
            .transpose()?,
        preset: cfg.preset.clone(),
        samples: cfg.samples,
        max_superpoints: cfg.max_superpoints,
        // The pipeline's stages register the source as it comes: no rotation search.
        rotations: 1,
        fpfh_nn: cfg.fpfh_nn,
    };
    let scene = match cfg.scene {
        SceneChoice::Indoor => Scene::Indoor,
        SceneChoice::Outdoor => Scene::Outdoor,
        SceneChoice::Auto => {
            anyhow::ensure!(!plan.pairs.is_empty(), "the input has no pairs");
            // The first pair whose clouds load (a bad MCAP message only fails its own pairs).
            let mut loader = CloudLoader::new(plan);
            let mut first_err = None;
            let mut scene = None;
            for p in &plan.pairs {
                match (loader.load(p.target), loader.load(p.source)) {
                    (Ok(target), Ok(source)) => {
                        scene = Some(opts.scene_for(&source, &target));
                        break;
                    }
                    (Err(e), _) | (_, Err(e)) => {
                        first_err.get_or_insert(e);
                    }
                }
            }
            match (scene, first_err) {
                (Some(s), _) => s,
                (None, Some(e)) => {
                    return Err(e.context("no pair's clouds could be read to detect the scene"))
                }
                (None, None) => unreachable!("pairs is not empty"),
            }
        }
    };
    let opts = RegisterOptions {
        scene: Some(scene),
        ..opts
    };
    Ok((opts, scene))
}

/// Where a stream's poses go: `OUT/poses_{kitti,tum}.txt`, or beside `x.mcap` as
/// `x_poses_{kitti,tum}.txt`.
fn trajectory_paths(output: &Path, mcap: bool) -> (PathBuf, PathBuf) {
    if mcap {
        let stem = output
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let dir = output.parent().unwrap_or(Path::new(""));
        (
            dir.join(format!("{stem}_poses_kitti.txt")),
            dir.join(format!("{stem}_poses_tum.txt")),
        )
    } else {
        (output.join("poses_kitti.txt"), output.join("poses_tum.txt"))
    }
}

/// `path` made absolute (stage processes may resolve it from another directory).
fn absolute(path: &Path) -> anyhow::Result<PathBuf> {
    std::path::absolute(path).with_context(|| format!("resolve {}", path.display()))
}

fn output_paths(output: &Path, force: bool) -> anyhow::Result<(PathBuf, Option<PathBuf>)> {
    let mcap = output
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
    let (results, mcap_path) = if mcap {
        (output.with_extension("jsonl"), Some(output.to_path_buf()))
    } else {
        (output.join("results.jsonl"), None)
    };
    if !force {
        for earlier in std::iter::once(&results).chain(mcap_path.as_ref()) {
            anyhow::ensure!(
                !earlier.exists(),
                "{} holds the results of an earlier run: pass --force to overwrite them, or choose another --output",
                earlier.display()
            );
        }
    }
    let dir = if mcap {
        output.parent().filter(|d| !d.as_os_str().is_empty())
    } else {
        Some(output)
    };
    if let Some(dir) = dir {
        std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    }
    Ok((results, mcap_path))
}

pub fn launch(req: &LaunchRequest) -> anyhow::Result<LaunchReport> {
    let stale = clean_stale_pipelines();
    if !stale.is_empty() {
        tracing::info!(
            "removed stale iceoryx2 files of {} dead pipeline(s)",
            stale.len()
        );
    }
    let placement = Placement::of(&req.config)?;
    let plan = plan_for_with(&req.input, &req.kitti_split, &req.inputs)?;
    let (options, scene) = pair_options(&req.config, &plan)?;
    if options.method == Method::Learned {
        // Fail here, before any process starts, when the weights cannot be loaded.
        load_model(&options, scene).context("the learned pipeline's model")?;
    }
    let mut pipeline_id = format!(
        "p{}x{}",
        std::process::id(),
        RUNS.fetch_add(1, Ordering::Relaxed)
    );
    if !placement.is_single_host() {
        // Process ids repeat across hosts: a random part keeps two hosts' runs apart.
        pipeline_id.push_str(&format!("-{:08x}", rand::random::<u32>()));
    }
    anyhow::ensure!(
        !req.inputs.mcap_clouds
            || req
                .output
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("mcap")),
        "--clouds is for an .mcap --output ({} is a folder)",
        req.output.display()
    );
    let (results_path, mcap_path) = output_paths(&req.output, req.force)?;
    let _ = std::fs::remove_file(&results_path);
    let _ = std::fs::remove_file(pids_path(&results_path));
    let run_dir = std::env::temp_dir().join(format!("d3former-run-{pipeline_id}"));
    std::fs::create_dir_all(&run_dir).with_context(|| format!("create {}", run_dir.display()))?;
    let spec = RunSpec {
        pipeline_id: pipeline_id.clone(),
        run_dir: run_dir.clone(),
        plan,
        options: options.clone(),
        mode: req.mode,
        window: req.config.window.max(1),
        qos: req.config.qos,
        results_path: results_path.clone(),
        mcap_clouds: req.inputs.mcap_clouds,
        mcap_path: mcap_path.clone(),
        trace_path: req.trace.clone(),
        summary_path: run_dir.join("summary.json"),
        config_json: serde_json::to_string(&req.config)?,
        live_idle_ms: req.config.live_idle_ms,
        rate_hz: req.config.rate_hz.filter(|r| *r > 0.0),
    };
    let spec_path = run_dir.join("run.json");
    spec.write(&spec_path)?;
    tracing::info!(
        "pipeline {pipeline_id}: {} pairs, {} clouds, method {}, scene {}, {} stage processes on {} host(s)",
        spec.plan.pairs.len(),
        spec.plan.clouds.len(),
        options.method,
        scene,
        placement.procs.values().map(Vec::len).sum::<usize>(),
        placement.procs.len()
    );
    let mut links = Vec::new();
    let result = (|| {
        let mut sup = Supervisor::with_procs(
            spec.clone(),
            &spec_path,
            &req.config,
            &placement.procs[&placement.home],
            true,
        )?;
        if !placement.is_single_host() {
            sup.with_remote(RemoteParts::connect(&spec, &req.config, &placement)?);
        }
        sup.show_progress(req.progress);
        sup.start()?;
        let outcome = sup.run();
        links = sup.link_stats();
        Ok::<_, anyhow::Error>((outcome?, sup.restarts + sup.remote_restarts()))
    })();
    let summary = std::fs::read_to_string(&spec.summary_path)
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok());
    let _ = std::fs::remove_dir_all(&run_dir);
    let _ = std::fs::remove_file(pids_path(&results_path));
    remove_pipeline_files(&pipeline_id);
    let (outcome, restarts) = result?;
    if let (Some(trace), false) = (&req.trace, links.is_empty()) {
        label_link_tracks(trace, &links)?;
    }
    let mut trajectory = None;
    if spec.plan.stream && outcome == Outcome::Finished {
        let (kitti, tum) = trajectory_paths(&req.output, mcap_path.is_some());
        let traj = write_trajectory(&spec.plan, &results_path, &kitti, &tum)?;
        for (pair, source, why) in &traj.failed {
            eprintln!(
                "[launch] trajectory: pair {pair} failed ({why}); scan {} keeps the previous pose (marked in {})",
                spec.plan.clouds[*source].name,
                tum.display()
            );
        }
        eprintln!(
            "[launch] trajectory ({} poses) in {} and {}",
            traj.poses.iter().flatten().count(),
            kitti.display(),
            tum.display()
        );
        trajectory = Some((kitti, tum));
    }
    Ok(LaunchReport {
        outcome,
        pipeline_id,
        results_path,
        summary,
        restarts,
        options,
        trajectory,
        links,
    })
}
