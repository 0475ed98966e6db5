//! Registration recall over 3DMatch / 3DLoMatch pairs: per scene, then over scenes.

use serde::{Deserialize, Serialize};

/// One evaluated pair: gt.log block `i j` (target = fragment `i`, source = fragment `j`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PairOutcome {
    pub scene: String,
    /// Fragment `i` of the gt.log block.
    pub target: usize,
    /// Fragment `j` of the gt.log block.
    pub source: usize,
    /// `rmse2 < 0.2^2` (false when the estimator failed).
    pub registered: bool,
}

/// Whether gt.log pair `i j` (target `i`, source `j`) counts for registration recall: the
/// benchmark leaves out neighbouring fragments, `j > i + 1`.
pub fn counts_for_recall(target: usize, source: usize) -> bool {
    source > target + 1
}

/// Recall of one scene over its pairs with `j > i + 1`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneRecall {
    pub scene: String,
    pub pairs: usize,
    pub registered: usize,
    pub recall: f64,
}

/// RR over pairs with `source > target + 1`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecallSummary {
    /// Mean over scenes of the per-scene recall (the benchmark's RR).
    pub rr: f64,
    /// Registered pairs / pairs, all scenes pooled.
    pub rr_pairs: f64,
    /// Pairs that count (`j > i + 1`).
    pub pairs: usize,
    pub registered: usize,
    /// Scenes in order of first appearance; scenes without a counting pair are left out.
    pub per_scene: Vec<SceneRecall>,
}

/// Registration recall: pairs with `source > target + 1` only, averaged per scene, then
/// over scenes (`rr`), and pooled (`rr_pairs`). All zero for no counting pair.
pub fn registration_recall(outcomes: &[PairOutcome]) -> RecallSummary {
    let mut per_scene: Vec<SceneRecall> = Vec::new();
    for o in outcomes
        .iter()
        .filter(|o| counts_for_recall(o.target, o.source))
    {
        let idx = match per_scene.iter().position(|s| s.scene == o.scene) {
            Some(i) => i,
            None => {
                per_scene.push(SceneRecall {
                    scene: o.scene.clone(),
                    pairs: 0,
                    registered: 0,
                    recall: 0.0,
                });
                per_scene.len() - 1
            }
        };
        per_scene[idx].pairs += 1;
        per_scene[idx].registered += o.registered as usize;
    }
    for s in &mut per_scene {
        s.recall = s.registered as f64 / s.pairs as f64;
    }
    let pairs: usize = per_scene.iter().map(|s| s.pairs).sum();
    let registered: usize = per_scene.iter().map(|s| s.registered).sum();
    let rr = if per_scene.is_empty() {
        0.0
    } else {
        per_scene.iter().map(|s| s.recall).sum::<f64>() / per_scene.len() as f64
    };
    let rr_pairs = if pairs == 0 {
        0.0
    } else {
        registered as f64 / pairs as f64
    };
    RecallSummary {
        rr,
        rr_pairs,
        pairs,
        registered,
        per_scene,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn o(scene: &str, target: usize, source: usize, registered: bool) -> PairOutcome {
        PairOutcome {
            scene: scene.into(),
            target,
            source,
            registered,
        }
    }

    #[test]
    fn scene_average_differs_from_pair_average() {
        let outcomes = [
            o("a", 0, 2, true),
            o("a", 0, 3, true),
            o("a", 1, 5, false),
            o("a", 0, 1, false), // j = i + 1: not counted
            o("b", 3, 9, true),
            o("b", 2, 3, true),  // not counted
            o("b", 4, 4, false), // not counted
        ];
        let r = registration_recall(&outcomes);
        assert_eq!(r.pairs, 4);
        assert_eq!(r.registered, 3);
        assert!((r.rr_pairs - 0.75).abs() < 1e-12);
        // Scene a: 2/3, scene b: 1/1 -> (2/3 + 1) / 2.
        assert!((r.rr - (2.0 / 3.0 + 1.0) / 2.0).abs() < 1e-12);
        assert_eq!(r.per_scene[0].scene, "a");
        assert_eq!(r.per_scene[1].pairs, 1);
    }

    #[test]
    fn no_counting_pairs_gives_zero() {
        let r = registration_recall(&[o("a", 0, 1, true)]);
        assert_eq!((r.rr, r.rr_pairs, r.pairs), (0.0, 0.0, 0));
        assert!(r.per_scene.is_empty());
    }
}
