//! The RKDL stage: saliency, superpoint matching, patch Sinkhorn, filtering
//! (docs/method.md §9). Key path: `optimal_transport.alpha` (init 1.0).

use candle_core::{DType, Tensor};
use candle_nn::VarBuilder;
use d3former_common::geometry::NeighborTable;
use d3former_common::{profile, Correspondences};
use rayon::prelude::*;

use crate::config::{RkdlConfig, SamplingPlan};
use crate::fine_matching::{mutual_topk, refilter, PatchCorr};
use crate::patches::{point_to_node_partition, Patches};
use crate::saliency::{dense_saliency, patch_saliency};
use crate::sinkhorn::{log_optimal_transport, OtProblem};
use crate::superpoint_matching::{match_superpoints, SuperpointMatch};
use crate::RkdlError;

/// One cloud's input to [`Rkdl::forward`].
#[derive(Clone, Copy, Debug)]
pub struct RkdlCloud<'a> {
    /// `[n_s, 3]` superpoints and `[n_s, c]` FEDL output features (unit rows).
    pub superpoints: &'a [[f32; 3]],
    pub superpoint_feats: &'a Tensor,
    /// `[n_d, 3]` dense points, `[n_d, c_d]` backbone dense features and their
    /// same-level radius neighbours `[n_d, k]`.
    pub dense_points: &'a [[f32; 3]],
    pub dense_feats: &'a Tensor,
    pub dense_neighbors: &'a NeighborTable,
}

/// What RKDL produces besides the correspondences (for LGR, PIR and profiling).
#[derive(Clone, Debug, Default)]
pub struct RkdlOutput {
    /// `patch[i]` indexes `superpoint_matches`.
    pub correspondences: Correspondences,
    pub superpoint_matches: Vec<SuperpointMatch>,
    /// Dense saliency `[n_d]` of each cloud.
    pub src_dense_saliency: Vec<f32>,
    pub tgt_dense_saliency: Vec<f32>,
    /// The patch partitions the matches index (`superpoint_matches[i].src` is a row of
    /// `src_patches`), for metrics on the patches (PIR).
    pub src_patches: Patches,
    pub tgt_patches: Patches,
}

#[derive(Clone, Debug)]
pub struct Rkdl {
    cfg: RkdlConfig,
    alpha: Tensor,
}

fn rows_f32(t: &Tensor) -> Result<Vec<f32>, RkdlError> {
    Ok(t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?)
}

impl Rkdl {
    /// `vb` is the model root (the slack lives at `optimal_transport.alpha`).
    pub fn new(vb: VarBuilder, cfg: &RkdlConfig) -> Result<Self, RkdlError> {
        cfg.validate()?;
        let alpha =
            vb.pp("optimal_transport")
                .get_with_hints((), "alpha", candle_nn::Init::Const(1.0))?;
        Ok(Self {
            cfg: cfg.clone(),
            alpha,
        })
    }

    pub fn config(&self) -> &RkdlConfig {
        &self.cfg
    }

    /// The learnable slack score (a `[]` tensor).
    pub fn alpha(&self) -> &Tensor {
        &self.alpha
    }

    /// Matches two clouds with the Table 1 plan for `samples`.
    ///
    /// # Shapes
    /// see [`RkdlCloud`]; returns at most `samples` correspondences.
    pub fn forward(
        &self,
        src: RkdlCloud<'_>,
        tgt: RkdlCloud<'_>,
        samples: usize,
    ) -> Result<RkdlOutput, RkdlError> {
        let plan = SamplingPlan::for_samples(samples)?;
        let cfg = &self.cfg;
        for (cloud, c) in [("source", &src), ("target", &tgt)] {
            check_cloud(cloud, c)?;
        }
        let c_s = src.superpoint_feats.dim(1)?;
        if tgt.superpoint_feats.dim(1)? != c_s
            || tgt.dense_feats.dim(1)? != src.dense_feats.dim(1)?
        {
            return Err(RkdlError::Input {
                cloud: "target",
                reason: "feature widths differ from the source's".into(),
            });
        }
        let c_d = src.dense_feats.dim(1)?;
        let k = cfg.num_points_in_patch;
        let span = profile::span("rkdl.patches");
        let (p_src, p_tgt) = (
            point_to_node_partition(src.superpoints, src.dense_points, k)?,
            point_to_node_partition(tgt.superpoints, tgt.dense_points, k)?,
        );
        drop(span);
        let span = profile::span("rkdl.saliency");
        let (ds_src, ds_tgt) = dense_saliency(
            src.dense_feats,
            src.dense_neighbors,
            tgt.dense_feats,
            tgt.dense_neighbors,
        )?;
        let sal = cfg.saliency_filter;
        let (sp_src, sp_tgt) = (
            patch_saliency(&p_src, &ds_src),
            patch_saliency(&p_tgt, &ds_tgt),
        );
        drop(span);
        let (n_s, n_t) = (src.superpoints.len(), tgt.superpoints.len());
        let span = profile::span("rkdl.superpoint_matching").flops(|| 2 * (n_s * n_t * c_s) as u64);
        let matches = match_superpoints(
            &rows_f32(src.superpoint_feats)?,
            &p_src.node_mask,
            &rows_f32(tgt.superpoint_feats)?,
            &p_tgt.node_mask,
            c_s,
            cfg.dual_normalization,
            plan.superpoint_feat,
            sal.then_some((
                plan.superpoint_saliency,
                sp_src.as_slice(),
                sp_tgt.as_slice(),
            )),
        );
        drop(span);
        let (f_src, f_tgt) = (rows_f32(src.dense_feats)?, rows_f32(tgt.dense_feats)?);
        let alpha = self.alpha.to_dtype(DType::F32)?.to_scalar::<f32>()?;
        let span = profile::span("rkdl.patch_scores").flops(|| {
            let valid = |p: &Patches, i: u32| p.row(i as usize).1.iter().filter(|&&v| v).count();
            let pairs: usize = matches
                .iter()
                .map(|m| valid(&p_tgt, m.tgt) * valid(&p_src, m.src))
                .sum();
            2 * (pairs * c_d) as u64
        });
        let patches = (&p_src, &p_tgt);
        let scores: Vec<Vec<f32>> = matches
            .par_iter()
            .map(|m| Self::patch_scores(m, patches, (&f_src, &f_tgt), c_d))
            .collect();
        drop(span);
        // Scaling-form Sinkhorn: two matrix-vector products of the (k + 1)^2 kernel per
        // iteration.
        let iterations = cfg.num_sinkhorn_iterations;
        let span = profile::span("rkdl.sinkhorn")
            .flops(|| (matches.len() * 4 * (k + 1) * (k + 1) * iterations) as u64);
        let per_match: Vec<Vec<PatchCorr>> = matches
            .par_iter()
            .zip(&scores)
            .map(|(m, sc)| self.match_patch(m, sc, patches, alpha, plan.dense_k))
            .collect();
        drop(span);
        // Flatten in match order, rows (target) then columns (source).
        let _span = profile::span("rkdl.filter");
        let mut all = Correspondences::default();
        let mut point_sal = Vec::new();
        for (mi, (m, corrs)) in matches.iter().zip(&per_match).enumerate() {
            let (t_idx, _) = p_tgt.row(m.tgt as usize);
            let (s_idx, _) = p_src.row(m.src as usize);
            for c in corrs {
                let (ti, si) = (
                    t_idx[c.row as usize] as usize,
                    s_idx[c.col as usize] as usize,
                );
                all.push(
                    src.dense_points[si],
                    tgt.dense_points[ti],
                    c.confidence,
                    mi as u32,
                );
                point_sal.push(ds_src[si] + ds_tgt[ti]);
            }
        }
        let kept = if sal {
            refilter(
                &all.weights,
                Some((&point_sal, plan.dense_saliency)),
                plan.dense_feat,
            )
        } else {
            refilter(&all.weights, None, Some(plan.samples))
        };
        let mut out = Correspondences::default();
        for i in kept {
            out.push(all.src[i], all.tgt[i], all.weights[i], all.patch[i]);
        }
        Ok(RkdlOutput {
            correspondences: out,
            superpoint_matches: matches,
            src_dense_saliency: ds_src,
            tgt_dense_saliency: ds_tgt,
            src_patches: p_src,
            tgt_patches: p_tgt,
        })
    }

    /// The scaled dense-feature scores `[k, k]` of one superpoint match's two patches
    /// (rows = target patch; masked-out slots stay 0).
    ///
    /// Eight source columns at a time: the column block's features transposed once
    /// (`[c, 8]`), then every lane sums its own products over the channels in channel
    /// order, starting from `-0.0` as `Iterator::sum` does: the bits of the one-pair dot
    /// products of [`Self::patch_scores_reference`] (a sequential sum does not vectorise
    /// within one pair; across pairs it does).
    fn patch_scores(
        m: &SuperpointMatch,
        (p_src, p_tgt): (&Patches, &Patches),
        (f_src, f_tgt): (&[f32], &[f32]),
        c: usize,
    ) -> Vec<f32> {
        const L: usize = 8;
        let (t_idx, t_mask) = p_tgt.row(m.tgt as usize);
        let (s_idx, s_mask) = p_src.row(m.src as usize);
        let (r, cols) = (t_idx.len(), s_idx.len());
        let scale = 1.0 / (c as f32).sqrt();
        let mut scores = vec![0.0f32; r * cols];
        let mut block = vec![0.0f32; c * L];
        // The unmasked columns (LiDAR patches are often mostly padding), eight at a time.
        let valid: Vec<usize> = (0..cols).filter(|&j| s_mask[j]).collect();
        for group in valid.chunks(L) {
            // `block[ch * L + l]`: channel `ch` of column `group[l]` (0 past the end).
            block.fill(0.0);
            for (l, &j) in group.iter().enumerate() {
                let b = &f_src[s_idx[j] as usize * c..(s_idx[j] as usize + 1) * c];
                for (ch, &x) in b.iter().enumerate() {
                    block[ch * L + l] = x;
                }
            }
            for i in 0..r {
                if !t_mask[i] {
                    continue;
                }
                let a = &f_tgt[t_idx[i] as usize * c..(t_idx[i] as usize + 1) * c];
                let mut acc = [-0.0f32; L];
                for (&x, b) in a.iter().zip(block.chunks_exact(L)) {
                    for l in 0..L {
                        acc[l] += x * b[l];
                    }
                }
                for (l, &j) in group.iter().enumerate() {
                    scores[i * cols + j] = acc[l] * scale;
                }
            }
        }
        scores
    }

    /// [`Self::patch_scores`] one pair at a time (the reference of its test).
    #[cfg(test)]
    fn patch_scores_reference(
        m: &SuperpointMatch,
        (p_src, p_tgt): (&Patches, &Patches),
        (f_src, f_tgt): (&[f32], &[f32]),
        c: usize,
    ) -> Vec<f32> {
        let (t_idx, t_mask) = p_tgt.row(m.tgt as usize);
        let (s_idx, s_mask) = p_src.row(m.src as usize);
        let (r, cols) = (t_idx.len(), s_idx.len());
        let scale = 1.0 / (c as f32).sqrt();
        let mut scores = vec![0.0f32; r * cols];
        for i in 0..r {
            if !t_mask[i] {
                continue;
            }
            let a = &f_tgt[t_idx[i] as usize * c..(t_idx[i] as usize + 1) * c];
            for j in 0..cols {
                if s_mask[j] {
                    let b = &f_src[s_idx[j] as usize * c..(s_idx[j] as usize + 1) * c];
                    scores[i * cols + j] = a.iter().zip(b).map(|(x, y)| x * y).sum::<f32>() * scale;
                }
            }
        }
        scores
    }

    /// Sinkhorn + mutual top-k of one superpoint match on its patch scores.
    fn match_patch(
        &self,
        m: &SuperpointMatch,
        scores: &[f32],
        (p_src, p_tgt): (&Patches, &Patches),
        alpha: f32,
        dense_k: usize,
    ) -> Vec<PatchCorr> {
        let (_, t_mask) = p_tgt.row(m.tgt as usize);
        let (_, s_mask) = p_src.row(m.src as usize);
        let (r, cols) = (t_mask.len(), s_mask.len());
        let p = OtProblem {
            scores,
            rows: r,
            cols,
            row_mask: t_mask,
            col_mask: s_mask,
        };
        let log = log_optimal_transport(&p, alpha, self.cfg.num_sinkhorn_iterations);
        let conf: Vec<f32> = (0..r * cols)
            .map(|e| log[(e / cols) * (cols + 1) + e % cols].exp())
            .collect();
        mutual_topk(
            &conf,
            r,
            cols,
            t_mask,
            s_mask,
            dense_k,
            self.cfg.confidence_threshold,
            self.cfg.mutual,
        )
    }
}

fn check_cloud(cloud: &'static str, c: &RkdlCloud<'_>) -> Result<(), RkdlError> {
    let bad = |reason: String| Err(RkdlError::Input { cloud, reason });
    let (ns, _) = c.superpoint_feats.dims2()?;
    let (nd, _) = c.dense_feats.dims2()?;
    if ns != c.superpoints.len() {
        return bad(format!(
            "{} superpoints but {} feature rows",
            c.superpoints.len(),
            ns
        ));
    }
    if nd != c.dense_points.len() {
        return bad(format!(
            "{} dense points but {} feature rows",
            c.dense_points.len(),
            nd
        ));
    }
    if c.dense_neighbors.num_queries != nd || c.dense_neighbors.num_support != nd {
        return bad(format!(
            "dense neighbour table {}x{} for {} points",
            c.dense_neighbors.num_queries, c.dense_neighbors.k, nd
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lane_patch_scores_give_the_bits_of_one_pair_at_a_time() {
        // Patches of 13 slots (a partial last block of 8), some masked; features with
        // mixed signs and zeros; widths with and without a remainder.
        let k = 13;
        let patches = |n_dense: usize, seed: usize| Patches {
            k,
            n_dense,
            knn: (0..3 * k)
                .map(|e| ((e * 7 + seed) % n_dense) as u32)
                .collect(),
            knn_mask: (0..3 * k).map(|e| !(e + seed).is_multiple_of(5)).collect(),
            node_mask: vec![true; 3],
        };
        for c in [32, 37, 1] {
            let (p_src, p_tgt) = (patches(50, 1), patches(40, 3));
            let feats = |n: usize, s: usize| -> Vec<f32> {
                (0..n * c)
                    .map(|i| match (i + s) % 17 {
                        0 => 0.0,
                        1 => -0.0,
                        v => (v as f32 - 8.5) / (3.0 + (i % 5) as f32),
                    })
                    .collect()
            };
            let (f_src, f_tgt) = (feats(50, 2), feats(40, 5));
            for (src, tgt) in [(0, 0), (1, 2), (2, 1)] {
                let m = SuperpointMatch {
                    src,
                    tgt,
                    score: 1.0,
                };
                let args = ((&p_src, &p_tgt), (f_src.as_slice(), f_tgt.as_slice()));
                let got = Rkdl::patch_scores(&m, args.0, args.1, c);
                let want = Rkdl::patch_scores_reference(&m, args.0, args.1, c);
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&got), bits(&want), "c {c}, match {src} -> {tgt}");
                assert!(got.iter().any(|&x| x != 0.0));
            }
        }
    }
}
