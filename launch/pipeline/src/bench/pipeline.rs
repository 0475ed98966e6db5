//! `d3former bench pipeline`: one stream of scans (consecutive pairs, odometry mode) through
//! the multi-process pipeline and through the same [`Registrar`] in this process,
//! sequentially, in the same run; prints both throughputs, their ratio and the stage that
//! bounds the pipeline.
//!
//! Two in-process baselines: `sequential` describes each cloud once and reuses it for both of
//! its pairs (what the pipeline does, so the ratio measures overlap, not caching), and
//! `register per pair` runs `register`'s steps for every pair (both clouds described anew).
//! Every baseline loads its clouds from the files, as the pipeline's source does.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use d3former_common::Transform;
use d3former_synth::{generate_indoor, IndoorConfig};

use crate::cloud_loader::CloudLoader;
use crate::config::PipelineConfig;
use crate::inputs::plan_for;
use crate::launcher::{launch, pair_options, LaunchRequest};
use crate::results::transform_rows;
use crate::spec::{Mode, Plan};
use crate::supervisor::Outcome;
use d3former_model::{CloudFeatures, Registrar};

/// What to measure.
#[derive(Clone, Debug)]
pub struct BenchRequest {
    /// Folder of scans (sorted by name; consecutive pairs).
    pub scans: PathBuf,
    pub config: PipelineConfig,
    /// Where the pipeline writes results.jsonl.
    pub out: PathBuf,
    /// Also time `register` per pair (describes every cloud twice).
    pub per_pair_baseline: bool,
    /// Run the pipeline before the in-process baselines (alternate rounds to cancel drift
    /// in the machine's other load).
    pub pipeline_first: bool,
}

/// One in-process run: wall time and the estimate per pair (`None`: failed).
pub struct SeqRun {
    pub wall_s: f64,
    /// Seconds spent in load, describe, match and pose.
    pub stage_s: [f64; 4],
    pub transforms: Vec<Option<Transform>>,
}

/// What was measured.
pub struct BenchReport {
    pub pairs: usize,
    pub pipeline_wall_s: f64,
    /// The sink's profile of the pipeline run (steady state: first input to last result).
    pub summary: Option<serde_json::Value>,
    pub sequential: SeqRun,
    pub per_pair: Option<SeqRun>,
    /// Pairs whose pipeline result equals the sequential one bit for bit (failures included).
    pub identical: usize,
}

/// A scan folder of `n` consecutive fragments of one generated indoor scene (seed `seed`):
/// reused when it exists, else generated into `dir` (a couple of minutes for 51 fragments).
pub fn synthetic_scans(dir: &Path, n: usize, seed: u64) -> anyhow::Result<PathBuf> {
    let scans = dir.join("scans");
    let done = dir.join("scans.done");
    if done.is_file() {
        return Ok(scans);
    }
    let raw = dir.join("synth");
    let cfg = IndoorConfig {
        seed,
        scenes: 1,
        fragments_per_scene: n.max(2),
        ..IndoorConfig::default()
    };
    tracing::info!(
        "generating {} fragments of one indoor scene into {} (once)",
        cfg.fragments_per_scene,
        raw.display()
    );
    generate_indoor(&raw, &cfg, &|_| {}).context("generate the synthetic scans")?;
    let fragments = raw.join("fragments").join(d3former_synth::scene_name(0));
    std::fs::create_dir_all(&scans).with_context(|| format!("create {}", scans.display()))?;
    for i in 0..cfg.fragments_per_scene {
        let from = fragments.join(format!("cloud_bin_{i}.ply"));
        let to = scans.join(format!("frame_{i:05}.ply"));
        let _ = std::fs::remove_file(&to);
        std::os::unix::fs::symlink(&from, &to).with_context(|| format!("link {}", to.display()))?;
    }
    std::fs::write(
        &done,
        format!("{} fragments, seed {seed}\n", cfg.fragments_per_scene),
    )?;
    Ok(scans)
}

/// The plan of `scans`, cut to its first `pairs` pairs.
pub fn stream_plan(scans: &Path, pairs: usize) -> anyhow::Result<Plan> {
    let mut plan = plan_for(scans, "test")?;
    anyhow::ensure!(
        plan.pairs.len() >= pairs,
        "{}: {} consecutive pairs, {pairs} asked for",
        scans.display(),
        plan.pairs.len()
    );
    plan.pairs.truncate(pairs);
    Ok(plan)
}

/// Each cloud described once, reused for both of its pairs, one pair after another.
pub fn run_sequential(plan: &Plan, registrar: &Registrar) -> anyhow::Result<SeqRun> {
    let start = Instant::now();
    let mut stage_s = [0f64; 4];
    let mut timed = |i: usize, t: Instant| stage_s[i] += t.elapsed().as_secs_f64();
    let mut loader = CloudLoader::new(plan);
    let mut cache: Vec<Option<anyhow::Result<CloudFeatures>>> =
        (0..plan.clouds.len()).map(|_| None).collect();
    let mut transforms = Vec::with_capacity(plan.pairs.len());
    for pair in &plan.pairs {
        for c in [pair.target, pair.source] {
            if cache[c].is_none() {
                let t = Instant::now();
                let cloud = loader.load(c);
                timed(0, t);
                let t = Instant::now();
                cache[c] = Some(cloud.and_then(|cloud| registrar.describe(&cloud)));
                timed(1, t);
            }
        }
        let t = match (&cache[pair.source], &cache[pair.target]) {
            (Some(Ok(s)), Some(Ok(t))) => {
                let t0 = Instant::now();
                let corr = registrar.correspond(s, t);
                timed(2, t0);
                let t0 = Instant::now();
                let r = corr
                    .ok()
                    .and_then(|c| registrar.estimate(&c).ok())
                    .map(|r| r.t_target_source);
                timed(3, t0);
                r
            }
            _ => None,
        };
        transforms.push(t);
        // Stream order: a cloud older than this pair's target is never used again.
        for c in cache.iter_mut().take(pair.target.min(pair.source)) {
            *c = None;
        }
    }
    Ok(SeqRun {
        wall_s: start.elapsed().as_secs_f64(),
        stage_s,
        transforms,
    })
}

/// `register`'s steps for every pair: load and describe both clouds, match, estimate.
pub fn run_per_pair(plan: &Plan, registrar: &Registrar) -> anyhow::Result<SeqRun> {
    let start = Instant::now();
    let mut stage_s = [0f64; 4];
    let mut loader = CloudLoader::new(plan);
    let mut transforms = Vec::with_capacity(plan.pairs.len());
    for pair in &plan.pairs {
        let t = Instant::now();
        let source = loader.load(pair.source)?;
        let target = loader.load(pair.target)?;
        stage_s[0] += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let (s, tg) = (registrar.describe(&source)?, registrar.describe(&target)?);
        stage_s[1] += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let corr = registrar.correspond(&s, &tg);
        stage_s[2] += t.elapsed().as_secs_f64();
        let t = Instant::now();
        transforms.push(
            corr.ok()
                .and_then(|c| registrar.estimate(&c).ok())
                .map(|r| r.t_target_source),
        );
        stage_s[3] += t.elapsed().as_secs_f64();
    }
    Ok(SeqRun {
        wall_s: start.elapsed().as_secs_f64(),
        stage_s,
        transforms,
    })
}

/// The pipeline's `T_target_source` per pair from results.jsonl, as printed (`None`: an
/// error line). Compared as text: serde_json's default float parsing is best-effort (may be
/// 1 ulp off), its printing is the exact shortest round-trip form.
fn pipeline_transforms(results: &Path, pairs: usize) -> anyhow::Result<Vec<Option<String>>> {
    let text =
        std::fs::read_to_string(results).with_context(|| format!("read {}", results.display()))?;
    let mut out = vec![None; pairs];
    let mut seen = vec![false; pairs];
    for line in text.lines() {
        let v: serde_json::Value =
            serde_json::from_str(line).with_context(|| format!("parse {line}"))?;
        if v.get("unplanned").is_some() {
            continue;
        }
        let pair = v["pair"].as_u64().context("result line without pair")? as usize;
        anyhow::ensure!(
            pair < pairs && !seen[pair],
            "pair {pair}: unexpected or duplicate line"
        );
        seen[pair] = true;
        out[pair] = raw_transform(line);
    }
    anyhow::ensure!(seen.iter().all(|s| *s), "results.jsonl misses pairs");
    Ok(out)
}

/// The raw text of the `T_target_source` array of a results line.
fn raw_transform(line: &str) -> Option<String> {
    let key = "\"T_target_source\":";
    let start = line.find(key)? + key.len();
    let len = line[start..].find("]]")? + 2;
    Some(line[start..start + len].to_string())
}

pub fn run(req: &BenchRequest, pairs: usize) -> anyhow::Result<BenchReport> {
    let plan = stream_plan(&req.scans, pairs)?;
    let (opts, scene) = pair_options(&req.config, &plan)?;
    let registrar = Registrar::new(&opts, scene)?;
    let in_process = || -> anyhow::Result<(SeqRun, Option<SeqRun>)> {
        tracing::info!("{pairs} pairs, in-process sequential (each cloud described once) ...");
        let sequential = run_sequential(&plan, &registrar)?;
        let per_pair = if req.per_pair_baseline {
            tracing::info!("in-process, register per pair ...");
            Some(run_per_pair(&plan, &registrar)?)
        } else {
            None
        };
        Ok((sequential, per_pair))
    };
    let mut baselines = if req.pipeline_first {
        None
    } else {
        Some(in_process()?)
    };
    // The pipeline reads a folder: give it exactly the planned scans.
    let input = req.out.join("input");
    let _ = std::fs::remove_dir_all(&input);
    std::fs::create_dir_all(&input).with_context(|| format!("create {}", input.display()))?;
    for (i, c) in plan.clouds.iter().enumerate().take(pairs + 1) {
        let crate::spec::CloudSource::File(path) = &c.source else {
            anyhow::bail!("scan {i} is not a file")
        };
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("ply");
        let target =
            std::fs::canonicalize(path).with_context(|| format!("resolve {}", path.display()))?;
        std::os::unix::fs::symlink(&target, input.join(format!("frame_{i:05}.{ext}")))?;
    }
    tracing::info!("multi-process pipeline ...");
    let launch_req = LaunchRequest {
        config: req.config.clone(),
        input,
        output: req.out.join("pipeline"),
        mode: Mode::Lossless,
        trace: Some(req.out.join("trace.json")),
        kitti_split: "test".into(),
        inputs: Default::default(),
        // Every round writes into the same folder.
        force: true,
        progress: false,
    };
    let start = Instant::now();
    let report = launch(&launch_req)?;
    let pipeline_wall_s = start.elapsed().as_secs_f64();
    anyhow::ensure!(
        report.outcome == Outcome::Finished,
        "the pipeline run was interrupted"
    );
    let (sequential, per_pair) = match baselines.take() {
        Some(b) => b,
        None => in_process()?,
    };
    let piped = pipeline_transforms(&report.results_path, pairs)?;
    let printed = |t: &Option<Transform>| t.as_ref().map(|t| transform_rows(t).to_string());
    let identical = piped
        .iter()
        .zip(&sequential.transforms)
        .filter(|(a, b)| **a == printed(b))
        .count();
    Ok(BenchReport {
        pairs,
        pipeline_wall_s,
        summary: report.summary,
        sequential,
        per_pair,
        identical,
    })
}

/// The comparison table.
pub fn format_report(r: &BenchReport) -> String {
    let rate = |s: f64| r.pairs as f64 / s.max(1e-9);
    let mut s = String::new();
    s.push_str(&format!("{} pairs (stream: consecutive scans)\n", r.pairs));
    s.push_str(&format!(
        "{:<44} {:>8} {:>10}\n",
        "run", "wall s", "pairs/s"
    ));
    let row = |name: &str, wall: f64| format!("{name:<44} {wall:>8.2} {:>10.2}\n", rate(wall));
    s.push_str(&row(
        "in-process sequential (cloud described once)",
        r.sequential.wall_s,
    ));
    if let Some(p) = &r.per_pair {
        s.push_str(&row("in-process, register per pair", p.wall_s));
    }
    s.push_str(&row(
        "pipeline (processes, incl. start + stop)",
        r.pipeline_wall_s,
    ));
    let steady = r.summary.as_ref().and_then(|v| v["pairs_per_s"].as_f64());
    if let Some(pps) = steady {
        s.push_str(&format!(
            "{:<44} {:>8} {:>10.2}\n",
            "pipeline steady state (first input..last result)", "", pps
        ));
    }
    let ratio = r.sequential.wall_s / r.pipeline_wall_s.max(1e-9);
    s.push_str(&format!("ratio pipeline / sequential: {ratio:.2}"));
    if let Some(pps) = steady {
        s.push_str(&format!(
            " (steady state {:.2})",
            pps / rate(r.sequential.wall_s)
        ));
    }
    if let Some(p) = &r.per_pair {
        s.push_str(&format!(
            "; pipeline / register per pair: {:.2}",
            p.wall_s / r.pipeline_wall_s.max(1e-9)
        ));
    }
    s.push('\n');
    if let Some(v) = &r.summary {
        let busy = v["busy"].as_object().map(|m| {
            m.iter()
                .map(|(k, v)| format!("{k} {:.0}%", v.as_f64().unwrap_or(0.0) * 100.0))
                .collect::<Vec<_>>()
                .join(", ")
        });
        s.push_str(&format!(
            "bounded by: {} (busy: {})\n",
            v["bounding_stage"].as_str().unwrap_or("?"),
            busy.unwrap_or_default()
        ));
    }
    let n = r.pairs as f64;
    let [load, describe, matching, pose] = r.sequential.stage_s;
    s.push_str(&format!(
        "sequential per pair: load {:.1} ms, describe {:.1} ms (one new cloud), match {:.1} ms, pose {:.1} ms\n",
        load * 1e3 / n,
        describe * 1e3 / n,
        matching * 1e3 / n,
        pose * 1e3 / n
    ));
    s.push_str(&format!(
        "results identical to sequential: {} of {} pairs\n",
        r.identical, r.pairs
    ));
    s
}
