//! One measured registration of a tiled pair, in its own process (`bench scale-run`, hidden),
//! so that the parent can read that process's peak RSS.

use std::time::Instant;

use anyhow::Context;
use d3former_common::metrics::{rre_deg, rte_m};
use d3former_common::PointCloud;
use serde::{Deserialize, Serialize};

use d3former_model::{CloudFeatures, RegisterOptions, Registrar, Scene, Timings};

/// What one run measured (one JSON line on the child's stdout).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ScaleSample {
    pub source_points: usize,
    pub target_points: usize,
    /// `(stage, ms)` in order: `describe_*` / `backbone_*`, `match` (FPFH) or `fedl` +
    /// `rkdl` (learned), `pose`.
    pub stages: Vec<(String, f64)>,
    pub total_ms: f64,
    /// Per cloud (source, target): FPFH described points; learned: superpoints FEDL saw.
    pub work_size: (usize, usize),
    pub correspondences: usize,
    pub rre_deg: Option<f64>,
    pub rte_m: Option<f64>,
    /// Set by the parent from `wait4`.
    #[serde(default)]
    pub peak_rss_mb: f64,
}

fn work_size(f: &CloudFeatures) -> usize {
    match f {
        CloudFeatures::Fpfh(d) => d.points.len(),
        CloudFeatures::Learned(l) => l.backbone.superpoints.len(),
    }
}

/// Registers `source` onto `target` with per-stage wall times (the learned `match` split
/// into FEDL and RKDL; the same functions `register` chains).
pub fn measure(
    source: &PointCloud,
    target: &PointCloud,
    opts: &RegisterOptions,
    scene: Scene,
    t_gt: Option<&d3former_common::Transform>,
) -> anyhow::Result<ScaleSample> {
    let registrar = Registrar::new(opts, scene)?;
    let start = Instant::now();
    let mut t = Timings::default();
    let learned = registrar.model().is_some();
    let per_cloud = if learned { "backbone" } else { "describe" };
    let s = t.time(&format!("{per_cloud}_source"), || {
        registrar.describe(source)
    })?;
    let g = t.time(&format!("{per_cloud}_target"), || {
        registrar.describe(target)
    })?;
    let corr = match (&s, &g) {
        (CloudFeatures::Learned(a), CloudFeatures::Learned(b)) => {
            let f = t.time("fedl", || registrar.fedl(a, b))?;
            t.time("rkdl", || registrar.rkdl(&f.src_feats, &f.tgt_feats, a, b))?
                .correspondences
        }
        _ => t.time("match", || registrar.correspond(&s, &g))?,
    };
    let result = t
        .time("pose", || registrar.estimate(&corr))
        .context("pose")?;
    let total_ms = start.elapsed().as_secs_f64() * 1e3;
    let est = &result.t_target_source;
    Ok(ScaleSample {
        source_points: source.len(),
        target_points: target.len(),
        stages: t.0,
        total_ms,
        work_size: (work_size(&s), work_size(&g)),
        correspondences: corr.len(),
        rre_deg: t_gt.map(|gt| rre_deg(est, gt)),
        rte_m: t_gt.map(|gt| rte_m(est, gt)),
        peak_rss_mb: 0.0,
    })
}
