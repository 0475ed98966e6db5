//! The sink's [`d3former_model::fitness`] evaluation: it re-reads a pair's clouds (the stages pass
//! only features and correspondences on) and keeps the last few, with the target's index,
//! so a scan stream reads and indexes each cloud once.

use std::collections::VecDeque;
use std::sync::Arc;

use d3former_common::{PointCloud, Transform};

use super::cloud_loader::CloudLoader;
use super::spec::Plan;
use d3former_model::{evaluate_fitness, Fitness, TargetIndex};

/// Clouds kept: a stream's pair `i` needs clouds `i` and `i + 1`, the next pair `i + 1`, `i + 2`.
const KEEP: usize = 3;

struct Kept {
    id: usize,
    cloud: Arc<PointCloud>,
    index: Option<Arc<TargetIndex>>,
}

pub struct FitCache {
    loader: CloudLoader,
    plan: Plan,
    threshold_m: f64,
    kept: VecDeque<Kept>,
}

impl FitCache {
    pub fn new(plan: &Plan, threshold_m: f64) -> Self {
        FitCache {
            loader: CloudLoader::new(plan),
            plan: plan.clone(),
            threshold_m,
            kept: VecDeque::new(),
        }
    }

    fn slot(&mut self, id: usize) -> anyhow::Result<usize> {
        if let Some(i) = self.kept.iter().position(|k| k.id == id) {
            return Ok(i);
        }
        let cloud = Arc::new(self.loader.load(id)?);
        if self.kept.len() == KEEP {
            self.kept.pop_front();
        }
        self.kept.push_back(Kept {
            id,
            cloud,
            index: None,
        });
        Ok(self.kept.len() - 1)
    }

    /// `fitness` / `inlier_rmse_m` of `t` for planned pair `pair`.
    pub fn evaluate(&mut self, pair: usize, t: &Transform) -> anyhow::Result<Fitness> {
        let p = self
            .plan
            .pairs
            .get(pair)
            .ok_or_else(|| anyhow::anyhow!("pair {pair} is not in the plan"))?;
        let (target_id, source_id) = (p.target, p.source);
        let ti = self.slot(target_id)?;
        if self.kept[ti].index.is_none() {
            let index = TargetIndex::new(&self.kept[ti].cloud, self.threshold_m)?;
            self.kept[ti].index = Some(Arc::new(index));
        }
        let index = self.kept[ti].index.clone().expect("built above");
        let si = self.slot(source_id)?;
        let source = self.kept[si].cloud.clone();
        Ok(evaluate_fitness(&source, &index, t))
    }
}
