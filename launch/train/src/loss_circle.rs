//! Overlap-aware circle loss on superpoints (docs/method.md §11; GeoTransformer's
//! `CoarseMatchingLoss` + `weighted_circle_loss`).
//!
//! With L2-normalised features, `d_ij = sqrt(2 - 2 f_i . f_j)`. A pair is positive
//! when its patch overlap is above `positive_overlap` (0.1), negative when the
//! overlap is exactly 0. The weights are computed from the detached distances:
//! `w_p = max(0, d - positive_optimal) * sqrt(overlap)` on positives (0 elsewhere),
//! `w_n = max(0, negative_optimal - d)` on negatives (0 elsewhere). Then per row
//! `L_row = softplus(lse_j(s (d - m_p) w_p) + lse_j(s (m_n - d) w_n)) / s`, the same
//! per column, averaged over the rows (columns) that have at least one positive and
//! one negative; the loss is the mean of the row and column averages.
//!
//! As in GeoTransformer, the log-sum-exps run over every entry of the row, so the
//! zero-weighted entries each contribute `exp(0)`.

use candle_core::{DType, Result, Tensor};
use serde::{Deserialize, Serialize};

/// Circle-loss numbers (GeoTransformer's; defaults: `configs/train/<family>.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CircleLossConfig {
    /// `m_p`.
    pub positive_margin: f64,
    /// `m_n`.
    pub negative_margin: f64,
    /// Distance below which a positive carries no weight.
    pub positive_optimal: f64,
    /// Distance above which a negative carries no weight.
    pub negative_optimal: f64,
    /// `s` (GeoTransformer: 24 for 3DMatch, 40 for KITTI).
    pub log_scale: f64,
    /// Overlap above which a superpoint pair is positive.
    pub positive_overlap: f64,
}

/// Numerically stable `softplus(x) = max(x, 0) + ln(1 + exp(-|x|))`.
pub fn softplus(x: &Tensor) -> Result<Tensor> {
    let tail = (x.abs()?.neg()?.exp()? + 1.0)?.log()?;
    x.relu()? + tail
}

/// Pairwise feature distances `sqrt(max(2 - 2 f_i . f_j, eps))` of normalised
/// features (the `eps = 1e-12` floor keeps the gradient finite at `d = 0`).
///
/// # Shapes
/// `target: [m, c]`, `source: [n, c]` -> `[m, n]`.
pub fn feature_distances(target: &Tensor, source: &Tensor) -> Result<Tensor> {
    let xy = target.matmul(&source.t()?)?; // [m, n]
    let d2 = xy.affine(-2.0, 2.0)?.clamp(1e-12, f64::INFINITY)?;
    d2.sqrt()
}

/// The detached part of the loss: weights and the rows / columns that count.
///
/// # Shapes
/// `pos_weights`, `neg_weights`: `[m, n]`; `rows` index `[0, m)`, `cols` `[0, n)`.
#[derive(Clone, Debug)]
pub struct CircleWeights {
    pub pos_weights: Tensor,
    pub neg_weights: Tensor,
    pub rows: Vec<u32>,
    pub cols: Vec<u32>,
}

impl CircleWeights {
    /// Weights from the (detached) distances `dist [m, n]` and the superpoint
    /// overlaps `(target_index, source_index, overlap)` of the pairs with overlap > 0
    /// (every other pair has overlap 0, i.e. is negative). Indices out of range are
    /// ignored.
    pub fn new(
        dist: &Tensor,
        overlaps: &[(u32, u32, f32)],
        cfg: &CircleLossConfig,
    ) -> Result<Self> {
        let (m, n) = dist.dims2()?;
        let d: Vec<f64> = dist
            .detach()
            .to_dtype(DType::F64)?
            .flatten_all()?
            .to_vec1()?;
        let mut ov = vec![0f64; m * n];
        for &(i, j, o) in overlaps {
            if (i as usize) < m && (j as usize) < n {
                ov[i as usize * n + j as usize] = o as f64;
            }
        }
        let mut pos_w = vec![0f64; m * n];
        let mut neg_w = vec![0f64; m * n];
        let (mut row_pos, mut row_neg) = (vec![false; m], vec![false; m]);
        let (mut col_pos, mut col_neg) = (vec![false; n], vec![false; n]);
        for i in 0..m {
            for j in 0..n {
                let k = i * n + j;
                if ov[k] > cfg.positive_overlap {
                    pos_w[k] = (d[k] - cfg.positive_optimal).max(0.0) * ov[k].sqrt();
                    row_pos[i] = true;
                    col_pos[j] = true;
                } else if ov[k] == 0.0 {
                    neg_w[k] = (cfg.negative_optimal - d[k]).max(0.0);
                    row_neg[i] = true;
                    col_neg[j] = true;
                }
            }
        }
        let (dev, dtype) = (dist.device(), dist.dtype());
        Ok(Self {
            pos_weights: Tensor::from_vec(pos_w, (m, n), dev)?.to_dtype(dtype)?,
            neg_weights: Tensor::from_vec(neg_w, (m, n), dev)?.to_dtype(dtype)?,
            rows: (0..m)
                .filter(|&i| row_pos[i] && row_neg[i])
                .map(|i| i as u32)
                .collect(),
            cols: (0..n)
                .filter(|&j| col_pos[j] && col_neg[j])
                .map(|j| j as u32)
                .collect(),
        })
    }
}

/// The differentiable part: the loss from distances and fixed weights. Returns
/// `None` when `w.is_empty()`.
///
/// # Shapes
/// `dist: [m, n]` -> scalar.
pub fn circle_loss_weighted(
    dist: &Tensor,
    w: &CircleWeights,
    cfg: &CircleLossConfig,
) -> Result<Option<Tensor>> {
    let s = cfg.log_scale;
    let pos_logits = (dist.affine(s, -s * cfg.positive_margin)? * &w.pos_weights)?; // [m, n]
    let neg_logits = (dist.affine(-s, s * cfg.negative_margin)? * &w.neg_weights)?; // [m, n]
    let side = |dim: usize, keep: &[u32]| -> Result<Option<Tensor>> {
        if keep.is_empty() {
            return Ok(None);
        }
        let lse = (pos_logits.log_sum_exp(dim)? + neg_logits.log_sum_exp(dim)?)?; // [m] or [n]
        let per = (softplus(&lse)? / s)?;
        let idx = Tensor::from_vec(keep.to_vec(), keep.len(), dist.device())?;
        Ok(Some(per.index_select(&idx, 0)?.mean_all()?))
    };
    // GeoTransformer averages the row and column means; with one side empty, use the other.
    Ok(match (side(1, &w.rows)?, side(0, &w.cols)?) {
        (Some(r), Some(c)) => Some(((r + c)? * 0.5)?),
        (Some(x), None) | (None, Some(x)) => Some(x),
        (None, None) => None,
    })
}

/// The overlap-aware circle loss (weights from the detached distances). Returns
/// `None` when no row and no column has both a positive and a negative.
///
/// # Shapes
/// `target_feats: [m, c]`, `source_feats: [n, c]` (L2-normalised) -> scalar.
pub fn circle_loss(
    target_feats: &Tensor,
    source_feats: &Tensor,
    overlaps: &[(u32, u32, f32)],
    cfg: &CircleLossConfig,
) -> Result<Option<Tensor>> {
    let dist = feature_distances(target_feats, source_feats)?; // [m, n]
    let w = CircleWeights::new(&dist, overlaps, cfg)?;
    circle_loss_weighted(&dist, &w, cfg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::{check_gradient, var_f64};
    use candle_core::Device;

    fn defaults() -> CircleLossConfig {
        crate::TrainConfig::defaults(crate::Layout::ThreeDMatch)
            .unwrap()
            .loss
            .circle
    }

    fn normalised(v: &[f64], rows: usize, cols: usize) -> Tensor {
        let t = Tensor::from_vec(v.to_vec(), (rows, cols), &Device::Cpu).unwrap();
        let norm = t.sqr().unwrap().sum_keepdim(1).unwrap().sqrt().unwrap();
        t.broadcast_div(&norm).unwrap()
    }

    #[test]
    fn hand_computed_two_by_two() {
        // Target 0 = source 0 direction rotated by 90 deg: d = sqrt(2).
        let t = normalised(&[1.0, 0.0, 0.0, 1.0], 2, 2);
        let s = normalised(&[0.0, 1.0, 1.0, 0.0], 2, 2);
        // (0,0) positive with overlap 0.25, (1,1) positive 1.0, the rest negative.
        let ov = [(0, 0, 0.25f32), (1, 1, 1.0)];
        let cfg = defaults();
        let loss: f64 = circle_loss(&t, &s, &ov, &cfg)
            .unwrap()
            .unwrap()
            .to_scalar()
            .unwrap();
        // Every d is sqrt 2 (positives) or 0 (negatives, floored at sqrt(1e-12)).
        let (r2, dn) = (2f64.sqrt(), 1e-6f64);
        let row = |o: f64| {
            let wp = (r2 - 0.1) * o.sqrt();
            let lp = (24.0 * (r2 - 0.1) * wp).exp() + 1.0; // the zero-weight entry adds exp(0)
            let wn = 1.4 - dn;
            let ln = (24.0 * (1.4 - dn) * wn).exp() + 1.0;
            let x = lp.ln() + ln.ln();
            (x.max(0.0) + (-x.abs()).exp().ln_1p()) / 24.0
        };
        let expect = ((row(0.25) + row(1.0)) / 2.0 + (row(0.25) + row(1.0)) / 2.0) / 2.0;
        assert!((loss - expect).abs() < 1e-9, "{loss} vs {expect}");
    }

    #[test]
    fn rows_without_positives_and_middle_overlaps_are_excluded() {
        let t = normalised(&[1.0, 0.2, 0.3, 1.0, -1.0, 0.5], 3, 2);
        let s = normalised(&[0.9, 0.1, 0.2, 1.0], 2, 2);
        let cfg = defaults();
        let dist = feature_distances(&t, &s).unwrap();
        // (2,1) has overlap 0.05: neither positive nor negative, so row 2 has no positive.
        let w = CircleWeights::new(&dist, &[(0, 0, 0.8), (1, 1, 0.6), (2, 1, 0.05)], &cfg).unwrap();
        assert_eq!(w.rows, vec![0, 1]);
        assert_eq!(w.cols, vec![0, 1]);
        let pw: Vec<Vec<f64>> = w.pos_weights.to_vec2().unwrap();
        let nw: Vec<Vec<f64>> = w.neg_weights.to_vec2().unwrap();
        let d: Vec<Vec<f64>> = dist.to_vec2().unwrap();
        assert_eq!((pw[2][1], nw[2][1]), (0.0, 0.0));
        assert!((pw[0][0] - (d[0][0] - 0.1).max(0.0) * 0.8f64.sqrt()).abs() < 1e-6);
        assert!((nw[2][0] - (1.4 - d[2][0]).max(0.0)).abs() < 1e-12);
        assert_eq!(pw[0][1], 0.0);
        assert!(circle_loss(&t, &s, &[], &cfg).unwrap().is_none());
        assert!(circle_loss(&t, &s, &[(0, 0, 0.05)], &cfg)
            .unwrap()
            .is_none());
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let tv = var_f64(&[0.3, -0.2, 0.9, 0.5, 0.7, -0.1, -0.4, 0.1, 0.6], (3, 3));
        let sv = var_f64(
            &[
                0.2, -0.1, 0.8, -0.6, 0.3, 0.2, 0.1, 0.9, -0.3, 0.5, 0.5, 0.5,
            ],
            (4, 3),
        );
        let ov = [(0u32, 0u32, 0.7f32), (1, 1, 0.3), (2, 2, 0.5), (0, 3, 0.05)];
        let cfg = CircleLossConfig {
            log_scale: 4.0,
            ..defaults()
        };
        let norm = |x: &Tensor| x.broadcast_div(&x.sqr()?.sum_keepdim(1)?.sqrt()?);
        let dist = |v: &[&Tensor]| feature_distances(&norm(v[0])?, &norm(v[1])?);
        // The weights are detached: hold them fixed at the base point, as autograd does.
        let w = CircleWeights::new(&dist(&[&tv, &sv]).unwrap(), &ov, &cfg).unwrap();
        assert!(w.pos_weights.sum_all().unwrap().to_scalar::<f64>().unwrap() > 0.0);
        check_gradient(
            &[&tv, &sv],
            |v| Ok(circle_loss_weighted(&dist(v)?, &w, &cfg)?.unwrap()),
            1e-6,
            1e-6,
        );
    }
}
