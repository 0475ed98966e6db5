//! The pairs of a benchmark folder, in one shape for `eval` (3DMatch-like or KITTI layout).

use std::path::{Path, PathBuf};

use anyhow::Context;
use d3former_common::io::{read_name_list, KittiBenchmark, ThreeDMatchBenchmark};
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

/// Which pairs of a benchmark folder `eval` reads (flattened into its arguments).
#[derive(clap::Args, Debug)]
pub struct PairSelection {
    /// The benchmark root (3DMatch: scene folders; KITTI: sequences/, poses/, pairs_<split>.txt).
    #[arg(long)]
    pub root: PathBuf,
    /// KITTI pair list to use (`pairs_<split>.txt`).
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Evaluate at most this many pairs (in file order).
    #[arg(long)]
    pub max_pairs: Option<usize>,
    /// 3DMatch layouts: evaluate only the scenes listed in this file, one per line
    /// (e.g. a synthetic dataset's `splits/test.txt`).
    #[arg(long)]
    pub scenes: Option<PathBuf>,
}

impl PairSelection {
    /// The selected pairs of `benchmark` in file order: those of the listed scenes, at most
    /// `--max-pairs` of them; an error when none is left.
    pub fn load(&self, benchmark: &str) -> anyhow::Result<Vec<EvalPair>> {
        let mut pairs = load_pairs(benchmark, &self.root, &self.split)?;
        if let Some(list) = &self.scenes {
            let keep: std::collections::HashSet<String> = read_name_list(list)
                .with_context(|| format!("reading the scene list {}", list.display()))?
                .into_iter()
                .collect();
            pairs.retain(|p| keep.contains(&p.scene));
        }
        pairs.truncate(self.max_pairs.unwrap_or(usize::MAX));
        anyhow::ensure!(
            !pairs.is_empty(),
            "{}: no pairs to evaluate",
            self.root.display()
        );
        Ok(pairs)
    }
}

/// Reads the pairs of `root` for `benchmark` (`3dmatch`, `3dlomatch` or `kitti`).
fn load_pairs(benchmark: &str, root: &Path, split: &str) -> anyhow::Result<Vec<EvalPair>> {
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
