//! Fine-matching loss (docs/method.md §11; GeoTransformer's `FineMatchingLoss`): the
//! negative log-likelihood of the Sinkhorn log-assignment at the labels.
//!
//! For each superpoint pair `p` with target patch `a = 0..k` and source patch
//! `b = 0..k` (padding masked out), the label set is
//! - `(a, b)` when `|tgt_a - T src_b| < radius` (0.05 m indoor, 0.6 m KITTI);
//! - `(a, k)` (slack column) for each valid target point with no such `b`;
//! - `(k, b)` (slack row) for each valid source point with no such `a`.
//!
//! The loss is `-mean(log_assign[labels])`.

use candle_core::{Result, Tensor};
use d3former_common::{cloud::transform_point, Transform};

/// Flat indices into `log_assign [p, k+1, k+1]` of the labelled entries.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FineLabels {
    pub indices: Vec<u32>,
    /// Patch pairs, points per patch.
    pub num_pairs: usize,
    pub k: usize,
    /// How many labels are true matches (the rest are slack labels).
    pub num_matches: usize,
}

/// One side of the patch pairs: points and validity, pair-major.
///
/// # Shapes
/// `points: [p * k]`, `masks: [p * k]`.
#[derive(Clone, Copy, Debug)]
pub struct PatchPoints<'a> {
    pub points: &'a [[f32; 3]],
    pub masks: &'a [bool],
}

impl FineLabels {
    /// Labels of `p` patch pairs of `k` points each under `t_target_source`.
    pub fn new(
        target: PatchPoints<'_>,
        source: PatchPoints<'_>,
        k: usize,
        t_target_source: &Transform,
        radius_m: f64,
    ) -> Self {
        let p = target.points.len().checked_div(k).unwrap_or(0);
        let r2 = radius_m * radius_m;
        let k1 = k + 1;
        let mut indices = Vec::new();
        let mut num_matches = 0;
        let mut col_hit = vec![false; k];
        for pair in 0..p {
            let base = pair * k;
            let src: Vec<[f64; 3]> = (0..k)
                .map(|b| {
                    let q = transform_point(t_target_source, &source.points[base + b]);
                    [q[0] as f64, q[1] as f64, q[2] as f64]
                })
                .collect();
            col_hit.iter_mut().for_each(|c| *c = false);
            let off = (pair * k1 * k1) as u32;
            for a in 0..k {
                if !target.masks[base + a] {
                    continue;
                }
                let t = target.points[base + a];
                let mut row_hit = false;
                for b in 0..k {
                    if !source.masks[base + b] {
                        continue;
                    }
                    let d2: f64 = (0..3).map(|c| (t[c] as f64 - src[b][c]).powi(2)).sum();
                    if d2 < r2 {
                        indices.push(off + (a * k1 + b) as u32);
                        num_matches += 1;
                        row_hit = true;
                        col_hit[b] = true;
                    }
                }
                if !row_hit {
                    indices.push(off + (a * k1 + k) as u32);
                }
            }
            for (b, &hit) in col_hit.iter().enumerate() {
                if source.masks[base + b] && !hit {
                    indices.push(off + (k * k1 + b) as u32);
                }
            }
        }
        indices.sort_unstable();
        Self {
            indices,
            num_pairs: p,
            k,
            num_matches,
        }
    }
}

/// `-mean(log_assign[labels])`; `None` without labels.
///
/// # Shapes
/// `log_assign: [p, k+1, k+1]` -> scalar.
pub fn fine_loss(log_assign: &Tensor, labels: &FineLabels) -> Result<Option<Tensor>> {
    if labels.indices.is_empty() {
        return Ok(None);
    }
    let idx = Tensor::from_vec(
        labels.indices.clone(),
        labels.indices.len(),
        log_assign.device(),
    )?;
    let picked = log_assign.flatten_all()?.index_select(&idx, 0)?; // [l]
    Ok(Some(picked.mean_all()?.neg()?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::{check_gradient, var_f64};

    #[test]
    fn labels_by_hand() {
        // One pair, k = 2. Target points 0 and 1; source point 0 maps onto target 0
        // under a 1 m x-shift, source point 1 is padding.
        let tgt = [[1.0, 0.0, 0.0], [5.0, 0.0, 0.0]];
        let src = [[0.01, 0.0, 0.0], [4.0, 0.0, 0.0]];
        let mut t = Transform::identity();
        t[(0, 3)] = 1.0;
        let labels = |t: &Transform| {
            let target = PatchPoints {
                points: &tgt,
                masks: &[true, true],
            };
            let source = PatchPoints {
                points: &src,
                masks: &[true, false],
            };
            FineLabels::new(target, source, 2, t, 0.05)
        };
        let l = labels(&t);
        // Entries of the 3x3 matrix: (0,0) match, (1,2) target 1 -> slack; source 0 matched.
        assert_eq!(l.indices, vec![0, 5]);
        assert_eq!(l.num_matches, 1);
        // Without the shift nothing matches: both targets and source 0 go to slack.
        let l0 = labels(&Transform::identity());
        assert_eq!(l0.indices, vec![2, 5, 6]);
        assert_eq!(l0.num_matches, 0);
    }

    #[test]
    fn loss_is_the_mean_negative_log_likelihood_and_its_gradient_checks() {
        let vals: Vec<f64> = (0..18).map(|i| -0.1 * i as f64).collect();
        let v = var_f64(&vals, (2, 3, 3));
        let labels = FineLabels {
            indices: vec![0, 5, 9 + 4, 9 + 6],
            num_pairs: 2,
            k: 2,
            num_matches: 2,
        };
        let loss: f64 = fine_loss(v.as_tensor(), &labels)
            .unwrap()
            .unwrap()
            .to_scalar()
            .unwrap();
        assert!((loss - (0.0 + 0.5 + 1.3 + 1.5) / 4.0).abs() < 1e-12);
        check_gradient(
            &[&v],
            |x| Ok(fine_loss(x[0], &labels)?.unwrap()),
            1e-6,
            1e-8,
        );
        assert!(fine_loss(v.as_tensor(), &FineLabels::default())
            .unwrap()
            .is_none());
    }
}
