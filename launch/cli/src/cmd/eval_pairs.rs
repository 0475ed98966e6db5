//! The pairs of a benchmark folder, in one shape for `eval` (3DMatch-like or KITTI layout).

use std::path::{Path, PathBuf};

use anyhow::Context;
use d3former_common::io::{KittiBenchmark, ThreeDMatchBenchmark};
use d3former_common::Transform;
use nalgebra::Matrix6;

/// One ground-truth pair and where its clouds are.
#[derive(Clone, Debug)]
pub struct EvalPair {
    pub scene: String,
    /// Fragment index (3DMatch) or frame number (KITTI) of the target.
    pub target_id: String,
    pub source_id: String,
    pub target_path: PathBuf,
    pub source_path: PathBuf,
    pub t_target_source: Transform,
    /// The 3DMatch `gt.info` block (identity on KITTI, where it is not used).
    pub info: Matrix6<f64>,
}

/// Reads the pairs of `root` for `benchmark` (`3dmatch`, `3dlomatch` or `kitti`).
pub fn load_pairs(benchmark: &str, root: &Path, split: &str) -> anyhow::Result<Vec<EvalPair>> {
    if benchmark == "kitti" {
        let bench = KittiBenchmark::open(root, split)?;
        return Ok(bench
            .pairs
            .iter()
            .map(|p| EvalPair {
                scene: format!("{:02}", p.seq),
                target_id: p.target.to_string(),
                source_id: p.source.to_string(),
                target_path: bench.velodyne_path(p.seq, p.target),
                source_path: bench.velodyne_path(p.seq, p.source),
                t_target_source: p.t_target_source,
                info: Matrix6::identity(),
            })
            .collect());
    }
    let bench = ThreeDMatchBenchmark::open(root)?;
    let mut pairs = Vec::with_capacity(bench.num_pairs());
    for scene in &bench.scenes {
        for gt in &scene.pairs {
            let info = gt.info.with_context(|| {
                format!(
                    "{}: gt.info has no block for pair {} {} (needed for the RMSE)",
                    scene.gt_dir.display(),
                    gt.target,
                    gt.source
                )
            })?;
            pairs.push(EvalPair {
                scene: scene.name.clone(),
                target_id: gt.target.to_string(),
                source_id: gt.source.to_string(),
                target_path: scene.fragment_path(gt.target)?,
                source_path: scene.fragment_path(gt.source)?,
                t_target_source: gt.t_target_source,
                info,
            });
        }
    }
    Ok(pairs)
}
