//! RANSAC over correspondences (docs/method.md §10): seeded, parallel, deterministic on any
//! thread count.
//!
//! Each iteration draws `sample_size` distinct correspondences, rejects the sample unless
//! every pair of sampled points has consistent edge lengths in source and target (like
//! Open3D's `CorrespondenceCheckerBasedOnEdgeLength`), fits an SVD to it, rejects it unless
//! the sample itself fits within the threshold (Open3D's distance checker), and counts the
//! inliers over all correspondences. The best hypothesis (most inliers; ties: lowest
//! iteration index) is refitted by least squares on its inliers.
//!
//! Determinism: iteration `i` draws from a ChaCha8 stream keyed by `(seed, i / 256)`, so
//! samples do not depend on scheduling. Scoring may stop early once a hypothesis can no
//! longer reach the best count seen so far; such a hypothesis is strictly worse than an
//! achieved count and so can never be the winner, whichever thread saw what first.

use std::sync::atomic::{AtomicUsize, Ordering};

use d3former_common::Correspondences;
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::PoseError;
use crate::residual::{inlier_stats, Motion32, Soa};
use crate::result::RegistrationResult;
use crate::svd::{to_transform, weighted_kabsch};

/// Iterations per random stream (and per parallel task).
const CHUNK: usize = 256;
/// Largest supported sample.
const MAX_SAMPLE: usize = 8;

/// RANSAC settings. Defaults are the indoor (3DMatch) preset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RansacConfig {
    /// Hypotheses drawn. Default 50,000.
    pub iterations: usize,
    /// Correspondences per hypothesis, 3..=8. Default 3 (4 for KITTI).
    pub sample_size: usize,
    /// Inlier residual bound (metres). Default 0.05 (0.3 outdoor).
    pub inlier_threshold_m: f64,
    /// Edge-length consistency: `min(d_src, d_tgt) >= ratio * max(d_src, d_tgt)` for
    /// every sampled pair. Default 0.9; 0 disables the check.
    pub edge_length_ratio: f64,
    /// Rounds of refit-on-inliers after the first refit, kept while the inlier count
    /// grows. Default 2.
    pub refine_iters: usize,
    /// Seed of the sample streams. Default 0.
    pub seed: u64,
}

impl Default for RansacConfig {
    fn default() -> Self {
        Self::indoor()
    }
}

impl RansacConfig {
    /// 3DMatch / 3DLoMatch: 50k iterations, 3 samples, 0.05 m.
    pub fn indoor() -> Self {
        Self {
            iterations: 50_000,
            sample_size: 3,
            inlier_threshold_m: 0.05,
            edge_length_ratio: 0.9,
            refine_iters: 2,
            seed: 0,
        }
    }

    /// KITTI: 50k iterations, 4 samples, 0.3 m.
    pub fn outdoor() -> Self {
        Self {
            sample_size: 4,
            inlier_threshold_m: 0.3,
            ..Self::indoor()
        }
    }
}

/// The best hypothesis of a set of iterations.
#[derive(Clone, Copy, Debug)]
struct Candidate {
    inliers: usize,
    iteration: usize,
    r: Matrix3<f64>,
    t: Vector3<f64>,
}

/// `a` if it beats `b`: more inliers, then the lower iteration index.
fn better(a: Option<Candidate>, b: Option<Candidate>) -> Option<Candidate> {
    match (a, b) {
        (Some(x), Some(y)) => {
            if (x.inliers, std::cmp::Reverse(x.iteration))
                >= (y.inliers, std::cmp::Reverse(y.iteration))
            {
                Some(x)
            } else {
                Some(y)
            }
        }
        (x, None) => x,
        (None, y) => y,
    }
}

/// A configured RANSAC estimator.
#[derive(Clone, Debug)]
pub struct Ransac {
    config: RansacConfig,
}

impl Ransac {
    pub fn new(config: RansacConfig) -> Result<Self, PoseError> {
        let c = &config;
        if !(3..=MAX_SAMPLE).contains(&c.sample_size) {
            return Err(PoseError::InvalidConfig(format!(
                "ransac sample_size {} not in 3..=8",
                c.sample_size
            )));
        }
        if !(c.inlier_threshold_m > 0.0 && c.inlier_threshold_m.is_finite()) {
            return Err(PoseError::InvalidConfig(format!(
                "ransac inlier_threshold_m {}",
                c.inlier_threshold_m
            )));
        }
        if !(0.0..=1.0).contains(&c.edge_length_ratio) {
            return Err(PoseError::InvalidConfig(format!(
                "ransac edge_length_ratio {}",
                c.edge_length_ratio
            )));
        }
        Ok(Self { config })
    }

    pub fn config(&self) -> &RansacConfig {
        &self.config
    }

    /// Estimates `T_target_source` from putative correspondences (weights and patches are
    /// ignored).
    ///
    /// # Shapes
    /// `corr.src`, `corr.tgt`: `[n, 3]`, n >= `sample_size`.
    pub fn forward(&self, corr: &Correspondences) -> Result<RegistrationResult, PoseError> {
        let c = &self.config;
        crate::input::validate(corr, "ransac", c.sample_size)?;
        let n = corr.len();
        let soa = Soa::new(&corr.src, &corr.tgt); // [n] x 6
        let thr = c.inlier_threshold_m as f32;
        let thr2 = thr * thr;
        let best_known = AtomicUsize::new(0);
        let num_chunks = c.iterations.div_ceil(CHUNK);

        let (best, scored) = (0..num_chunks)
            .into_par_iter()
            .map(|chunk| self.run_chunk(corr, &soa, chunk, thr2, &best_known))
            .reduce(|| (None, 0), |(a, na), (b, nb)| (better(a, b), na + nb));
        let best = best.ok_or(PoseError::NoValidHypothesis {
            iterations: c.iterations,
        })?;

        // Least-squares refit on the inliers, repeated while the inlier count grows.
        let (mut r, mut t) = (best.r, best.t);
        let mut res2 = soa.residuals2(&r, &t);
        let mut count = inlier_stats(&res2, c.inlier_threshold_m).0;
        let mut refine_iters = 0;
        for round in 0..=c.refine_iters {
            let thr2_64 = c.inlier_threshold_m * c.inlier_threshold_m;
            let idx: Vec<usize> = (0..n).filter(|&i| res2[i] < thr2_64).collect();
            let src: Vec<[f32; 3]> = idx.iter().map(|&i| corr.src[i]).collect();
            let tgt: Vec<[f32; 3]> = idx.iter().map(|&i| corr.tgt[i]).collect();
            let Ok((r2, t2)) = weighted_kabsch(&src, &tgt, None) else {
                break;
            };
            let res2_new = soa.residuals2(&r2, &t2);
            let count_new = inlier_stats(&res2_new, c.inlier_threshold_m).0;
            // The first refit is always taken; later ones only while the count grows.
            if round > 0 && count_new <= count {
                break;
            }
            (r, t, res2, count) = (r2, t2, res2_new, count_new);
            refine_iters += 1;
        }
        let (num_inliers, inlier_rmse_m) = inlier_stats(&res2, c.inlier_threshold_m);
        Ok(RegistrationResult {
            t_target_source: to_transform(&r, &t),
            num_inliers,
            inlier_rmse_m,
            num_correspondences: n,
            num_hypotheses: c.iterations,
            num_hypotheses_scored: scored,
            refine_iters,
        })
    }

    /// Iterations `[chunk * CHUNK, (chunk + 1) * CHUNK)`: the best candidate and how many
    /// samples passed the checks.
    fn run_chunk(
        &self,
        corr: &Correspondences,
        soa: &Soa,
        chunk: usize,
        thr2: f32,
        best_known: &AtomicUsize,
    ) -> (Option<Candidate>, usize) {
        let c = &self.config;
        let n = corr.len();
        let k = c.sample_size;
        let mut rng = ChaCha8Rng::seed_from_u64(c.seed);
        rng.set_stream(chunk as u64);
        let mut best: Option<Candidate> = None;
        let mut scored = 0;
        let mut idx = [0usize; MAX_SAMPLE];
        let mut src = [[0.0f32; 3]; MAX_SAMPLE];
        let mut tgt = [[0.0f32; 3]; MAX_SAMPLE];
        let end = ((chunk + 1) * CHUNK).min(c.iterations);
        for iteration in chunk * CHUNK..end {
            for a in 0..k {
                idx[a] = loop {
                    let i = rng.random_range(0..n);
                    if !idx[..a].contains(&i) {
                        break i;
                    }
                };
                src[a] = corr.src[idx[a]];
                tgt[a] = corr.tgt[idx[a]];
            }
            if !edges_consistent(&src[..k], &tgt[..k], c.edge_length_ratio as f32) {
                continue;
            }
            let Ok((r, t)) = weighted_kabsch(&src[..k], &tgt[..k], None) else {
                continue;
            };
            let m = Motion32::new(&r, &t);
            let sample_fits = (0..k).all(|a| m.residual2(&src[a], &tgt[a]) < thr2);
            if !sample_fits {
                continue;
            }
            scored += 1;
            let at_least = best_known.load(Ordering::Relaxed);
            let Some(inliers) = soa.count_bounded(&m, thr2, at_least) else {
                continue;
            };
            best_known.fetch_max(inliers, Ordering::Relaxed);
            let cand = Some(Candidate {
                inliers,
                iteration,
                r,
                t,
            });
            best = better(best, cand);
        }
        (best, scored)
    }
}

/// Every pair of sampled points has `min(d_src, d_tgt) >= ratio * max(d_src, d_tgt)`.
fn edges_consistent(src: &[[f32; 3]], tgt: &[[f32; 3]], ratio: f32) -> bool {
    let d = |p: &[f32; 3], q: &[f32; 3]| {
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    };
    for a in 0..src.len() {
        for b in a + 1..src.len() {
            let ds = d(&src[a], &src[b]);
            let dt = d(&tgt[a], &tgt[b]);
            if ds.min(dt) < ratio * ds.max(dt) {
                return false;
            }
        }
    }
    true
}

#[cfg(test)]
mod tests;
