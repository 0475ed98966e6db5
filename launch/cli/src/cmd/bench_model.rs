//! `d3former bench model [SOURCE TARGET]`: where the learned path's time goes, with FLOPs.
//!
//! One pair is registered `--repeat` times in this process after one warm-up run. Each
//! run records the stages' named spans ([`d3former_common::profile`]); the table gives, per
//! step, the median over runs of its summed wall time, the FLOPs the stage counts
//! (multiply-add = 2), GFLOP/s, and that rate as a share of the matmul peak: the best of
//! several 1024^3 f32 candle matmuls measured in the same run, on the same threads.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use candle_core::{Device, Tensor};
use d3former_common::io::{read_cloud, read_transform};
use d3former_common::profile::{self, SpanTotal};
use d3former_common::PointCloud;
use serde::Serialize;

use super::output::write_json;
use crate::choices::{EstimatorArg, LearnedModelArgs};
use d3former_model::{load_weights, Method, RegisterOptions, Registrar, Scene};
use d3former_train::{build_model, train_losses, Layout, Segmenter, TrainConfig};

#[derive(clap::Args, Debug)]
pub struct ModelArgs {
    /// The cloud to register (with TARGET); default: the generated indoor pair of `demo`.
    #[arg(requires = "target")]
    pub source: Option<PathBuf>,
    /// The cloud it is registered onto.
    pub target: Option<PathBuf>,
    /// Seed of the generated pair (without SOURCE TARGET).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[command(flatten)]
    pub learned: LearnedModelArgs,
    /// Pose estimator (as `register`).
    #[arg(long, value_enum, default_value_t = EstimatorArg::Ransac)]
    pub estimator: EstimatorArg,
    /// RANSAC iterations.
    #[arg(long, default_value_t = 50_000)]
    pub ransac_iters: usize,
    /// Also profile one training step on the pair (forward, losses, backward; `indoor-small`
    /// recipe: the model's own segmentation, 3DMatch or KITTI losses by scene), with this
    /// ground-truth T_target_source (4x4 text or .npy).
    #[arg(long)]
    pub train_gt: Option<PathBuf>,
    /// Timed runs after the warm-up (the table shows medians).
    #[arg(long, default_value_t = 5)]
    pub repeat: usize,
    /// Also write the rows as JSON to this file, or `-` for stdout.
    #[arg(long)]
    pub json: Option<String>,
}

/// One step of the table.
#[derive(Clone, Debug, Serialize)]
pub struct ModelRow {
    /// Dotted span name (`fedl.self`: the `self` step of `fedl`).
    pub step: String,
    /// Spans of this name per run.
    pub calls: usize,
    /// Median over runs of the summed wall time.
    pub ms: f64,
    /// FLOPs per run (a parent without its own count: the sum of its children's).
    pub gflop: f64,
    pub gflops_per_s: f64,
    /// `gflops_per_s` over the matmul peak.
    pub peak_share: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct ModelReport {
    pub preset: String,
    pub points: [usize; 2],
    pub matmul_peak_gflops: f64,
    pub end_to_end_ms: f64,
    pub peak_rss_mb: f64,
    pub threads: usize,
    pub rows: Vec<ModelRow>,
    /// With `--train-gt`: one training step, the same way.
    pub train: Option<TrainReport>,
}

#[derive(Clone, Debug, Serialize)]
pub struct TrainReport {
    /// Median wall time of a whole step (forward, losses, backward; no optimiser update).
    pub step_ms: f64,
    pub rows: Vec<ModelRow>,
}

/// Best GFLOP/s of a 1024^3 f32 matmul (candle, all threads) over a few tries.
pub fn matmul_peak_gflops() -> anyhow::Result<f64> {
    let n = 1024;
    let a = Tensor::randn(0f32, 1.0, (n, n), &Device::Cpu)?;
    let b = Tensor::randn(0f32, 1.0, (n, n), &Device::Cpu)?;
    a.matmul(&b)?; // warm-up: thread pool, pages
    let mut best = f64::MAX;
    for _ in 0..8 {
        let t = Instant::now();
        let c = a.matmul(&b)?;
        best = best.min(t.elapsed().as_secs_f64());
        drop(c);
    }
    Ok(2.0 * (n * n * n) as f64 / best / 1e9)
}

fn peak_rss_mb() -> f64 {
    // SAFETY: an all-zero rusage is a valid value that getrusage overwrites.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: RUSAGE_SELF with a valid pointer to an owned rusage.
    let r = unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) };
    match r {
        // Linux reports ru_maxrss in KiB.
        0 => ru.ru_maxrss as f64 / 1024.0,
        _ => f64::NAN,
    }
}

/// The median (the mean of the middle two for an even count; NaN when empty).
pub(super) fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// Runs `f` `repeat` times with the spans recorded: the median wall time (ms) and the rows.
fn profiled_runs<T>(
    repeat: usize,
    peak_gflops: f64,
    f: impl Fn() -> anyhow::Result<T>,
) -> anyhow::Result<(f64, Vec<ModelRow>)> {
    let (mut runs, mut walls) = (Vec::with_capacity(repeat), Vec::with_capacity(repeat));
    for _ in 0..repeat {
        // Every run computes FEDL's geometric indices itself: the pair repeats, and a
        // stream's reuse of a cloud's indices is not what a run of one pair costs.
        d3former_fedl::forget_shared_indices();
        let t = Instant::now();
        let (out, records) = profile::record(&f);
        walls.push(t.elapsed().as_secs_f64() * 1e3);
        out?;
        runs.push(profile::totals(&records));
    }
    Ok((median(walls), rows_from_runs(&runs, peak_gflops)))
}

/// The rows from every run's span totals: steps in first-seen order, median times, and a
/// parent's FLOPs summed from its children where it counts none of its own.
pub fn rows_from_runs(runs: &[Vec<SpanTotal>], peak_gflops: f64) -> Vec<ModelRow> {
    let mut names: Vec<String> = Vec::new();
    for run in runs {
        for t in run {
            if !names.contains(&t.name) {
                names.push(t.name.clone());
            }
        }
    }
    let names = tree_order(&names);
    let find = |run: &[SpanTotal], name: &str| run.iter().find(|t| t.name == name).cloned();
    let mut rows: Vec<ModelRow> = names
        .iter()
        .map(|name| {
            let ms = median(
                runs.iter()
                    .map(|r| find(r, name).map_or(0.0, |t| t.seconds * 1e3))
                    .collect(),
            );
            let first = runs.iter().find_map(|r| find(r, name));
            ModelRow {
                step: name.clone(),
                calls: first.as_ref().map_or(0, |t| t.calls),
                ms,
                gflop: first.map_or(0.0, |t| t.flops as f64 / 1e9),
                gflops_per_s: 0.0,
                peak_share: 0.0,
            }
        })
        .collect();
    for i in 0..rows.len() {
        if rows[i].gflop == 0.0 {
            let prefix = format!("{}.", rows[i].step);
            // Direct children only: a grandchild is already inside its parent's sum.
            let sum: f64 = rows
                .iter()
                .filter(|r| {
                    r.step
                        .strip_prefix(&prefix)
                        .is_some_and(|rest| !rest.contains('.'))
                })
                .map(|r| r.gflop)
                .sum();
            rows[i].gflop = sum;
        }
    }
    for r in &mut rows {
        if r.gflop > 0.0 && r.ms > 0.0 {
            r.gflops_per_s = r.gflop / (r.ms / 1e3);
            r.peak_share = r.gflops_per_s / peak_gflops;
        }
    }
    rows
}

/// `names` (dotted, in the order their spans closed: children before their parent) as a
/// tree walked depth-first: each parent before its children, siblings in the order their
/// first span closed.
fn tree_order(names: &[String]) -> Vec<String> {
    let parent = |n: &str| -> Option<String> {
        let (p, _) = n.rsplit_once('.')?;
        names.iter().any(|x| x == p).then(|| p.to_string())
    };
    // A subtree's place: the first position of any of its names.
    let first = |n: &str| {
        names
            .iter()
            .position(|x| x == n || x.starts_with(&format!("{n}.")))
            .unwrap_or(usize::MAX)
    };
    fn walk(
        of: Option<&str>,
        names: &[String],
        parent: &dyn Fn(&str) -> Option<String>,
        first: &dyn Fn(&str) -> usize,
        out: &mut Vec<String>,
    ) {
        let mut kids: Vec<&String> = names
            .iter()
            .filter(|n| parent(n).as_deref() == of)
            .collect();
        kids.sort_by_key(|n| first(n));
        for k in kids {
            out.push(k.clone());
            walk(Some(k), names, parent, first, out);
        }
    }
    let mut out = Vec::with_capacity(names.len());
    walk(None, names, &parent, &first, &mut out);
    out
}

/// The table as printed.
pub fn format_report(r: &ModelReport) -> String {
    let mut s = format!(
        "bench model: preset {}, {} / {} points (source / target), {} threads\n\
         matmul peak (1024^3 f32, candle, same run): {:.1} GFLOP/s\n\n",
        r.preset, r.points[0], r.points[1], r.threads, r.matmul_peak_gflops
    );
    s += &format_rows(&r.rows);
    s += &format!(
        "\nend to end (median of the runs' wall time): {:.1} ms; peak RSS {:.0} MB\n",
        r.end_to_end_ms, r.peak_rss_mb
    );
    if let Some(t) = &r.train {
        s += &format!(
            "\ntraining step (forward, losses, backward; no optimiser update): {:.1} ms\n\n",
            t.step_ms
        );
        s += &format_rows(&t.rows);
    }
    s
}

fn format_rows(rows: &[ModelRow]) -> String {
    let mut s = format!(
        "{:<34} {:>5} {:>9} {:>8} {:>9} {:>7}\n",
        "step", "calls", "ms", "GFLOP", "GFLOP/s", "peak"
    );
    for row in rows {
        let depth = row.step.matches('.').count();
        let label = row.step.rsplit('.').next().unwrap_or(&row.step);
        let name = format!("{}{}", "  ".repeat(depth), label);
        let (gf, rate, share) = match row.gflop > 0.0 {
            true => (
                format!("{:.3}", row.gflop),
                format!("{:.1}", row.gflops_per_s),
                format!("{:.0}%", row.peak_share * 100.0),
            ),
            false => ("-".into(), "-".into(), "-".into()),
        };
        s += &format!(
            "{name:<34} {:>5} {:>9.2} {gf:>8} {rate:>9} {share:>7}\n",
            row.calls, row.ms
        );
    }
    s
}

/// One training step on the pair, `repeat` times after a warm-up: the model's training
/// forward, both losses and the backward (spans `backward` and, inside it, the kernels that
/// open their own), without the optimiser update.
fn train_step(
    registrar: &Registrar,
    (source, target): (&PointCloud, &PointCloud),
    t_target_source: &d3former_common::Transform,
    repeat: usize,
    peak: f64,
) -> anyhow::Result<TrainReport> {
    // The same weights as trainable variables (the inference model holds constants).
    let (model_cfg, tensors) = load_weights(&registrar.opts, registrar.scene)?.into_parts();
    let model = &build_model(&model_cfg, tensors, 0)?;
    let cfg = TrainConfig::defaults(match registrar.scene {
        Scene::Outdoor => Layout::Kitti,
        Scene::Indoor => Layout::ThreeDMatch,
    })?;
    let seed = cfg.seed;
    let pt = model.prepare_training(&target.points, seed)?;
    let ps = model.prepare_training(&source.points, seed ^ 1)?;
    let step = || -> anyhow::Result<()> {
        let losses = train_losses(
            model,
            Segmenter::Own,
            &pt,
            &ps,
            t_target_source,
            &cfg.loss,
            seed,
        )?
        .context("the pair has no GT superpoint overlap: nothing to train on")?;
        let _span = profile::span("backward");
        losses.total.backward()?;
        Ok(())
    };
    step()?;
    let (step_ms, rows) = profiled_runs(repeat, peak, step)?;
    Ok(TrainReport { step_ms, rows })
}

fn load_pair(args: &ModelArgs) -> anyhow::Result<(PointCloud, PointCloud)> {
    match (&args.source, &args.target) {
        (Some(s), Some(t)) => Ok((read_cloud(s)?, read_cloud(t)?)),
        _ => {
            let pair =
                d3former_synth::generate_pair(args.seed).context("generate the synthetic pair")?;
            Ok((pair.source, pair.target))
        }
    }
}

pub fn run(args: ModelArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.repeat >= 1, "--repeat must be at least 1");
    let (source, target) = load_pair(&args)?;
    let opts = RegisterOptions {
        method: Method::Learned,
        estimator: args.estimator.into(),
        ransac_iters: args.ransac_iters,
        ..args.learned.options()
    };
    let scene = opts.scene_for(&source, &target);
    let registrar = Registrar::new(&opts, scene)?;
    let preset = registrar
        .model()
        .map(|m| m.cfg.name.clone())
        .unwrap_or_default();
    let peak = matmul_peak_gflops()?;
    // Warm-up: first-touch pages, thread pool, lazily built tables.
    registrar.register(&source, &target, None)?;
    let (end_to_end_ms, rows) = profiled_runs(args.repeat, peak, || {
        registrar.register(&source, &target, None)
    })?;
    let train = match &args.train_gt {
        Some(gt) => Some(train_step(
            &registrar,
            (&source, &target),
            &read_transform(gt)?,
            args.repeat,
            peak,
        )?),
        None => None,
    };
    let report = ModelReport {
        preset,
        points: [source.len(), target.len()],
        matmul_peak_gflops: peak,
        end_to_end_ms,
        peak_rss_mb: peak_rss_mb(),
        threads: rayon::current_num_threads(),
        rows,
        train,
    };
    if let Some(dest) = &args.json {
        write_json(dest, &report)?;
    }
    // JSON on stdout takes the table's place there.
    if args.json.as_deref() != Some("-") {
        print!("{}", format_report(&report));
    }
    std::io::stdout().flush()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn total(name: &str, calls: usize, ms: f64, flops: u64) -> SpanTotal {
        SpanTotal {
            name: name.into(),
            calls,
            seconds: ms / 1e3,
            flops,
        }
    }

    #[test]
    fn rows_take_medians_and_sum_direct_children_into_a_parent_without_a_count() {
        let run = |ms: f64| {
            vec![
                total("fedl.self.geo_scores", 6, ms, 2_000_000_000),
                total("fedl.self", 6, 2.0 * ms, 4_000_000_000),
                total("fedl.cross", 6, ms, 1_000_000_000),
                total("fedl", 1, 4.0 * ms, 0),
                total("pose", 1, 1.0, 0),
            ]
        };
        let rows = rows_from_runs(&[run(10.0), run(30.0), run(20.0)], 100.0);
        let fedl = rows.iter().find(|r| r.step == "fedl").unwrap();
        // Children fedl.self (4) + fedl.cross (1); the grandchild is inside fedl.self.
        assert_eq!(fedl.gflop, 5.0);
        assert_eq!(fedl.ms, 80.0); // median of 40, 120, 80
        assert!((fedl.gflops_per_s - 62.5).abs() < 1e-9);
        assert!((fedl.peak_share - 0.625).abs() < 1e-9);
        let pose = rows.iter().find(|r| r.step == "pose").unwrap();
        assert_eq!((pose.gflop, pose.gflops_per_s), (0.0, 0.0));
        // Parents first, then their children in order.
        let order: Vec<&str> = rows.iter().map(|r| r.step.as_str()).collect();
        assert_eq!(
            order,
            [
                "fedl",
                "fedl.self",
                "fedl.self.geo_scores",
                "fedl.cross",
                "pose"
            ]
        );
    }
}
