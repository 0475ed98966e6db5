//! Fused position scores of geometric self-attention at inference.
//!
//! `score_p[h, i, j] = q_i^h . (W_P r_ij + b_P)^h` is rewritten as
//! `qt_i^h . r_ij + q_i^h . b_P^h` with `qt_i^h = (W_P^h)^T q_i^h` (`[d]`), and
//! `r_ij = W_D emb(rho_ij) + b_D + reduce_m (W_A emb(theta_ij^m) + b_A)` is
//! interpolated from the tables chunk by chunk in registers and consumed at once:
//! `O(N^2 (k + 1 + H) d)` work and `O(H N)` extra memory per row instead of
//! GeoTransformer's `O(N^2 k d^2)` work and `[N, N, k, d]` memory.
//!
//! The kernel is compiled twice (baseline and AVX2, picked at run time by `avx2_dispatch!`);
//! both use the same operations in the same order (8 lanes, no fused multiply-add),
//! so they give bit-identical results.

use rayon::prelude::*;

use crate::config::AngleReduction;
use crate::embedding::GeoTables;
use crate::geometry::GeoIndices;

const LANES: usize = 8;

impl GeoTables {
    /// `out = r_ij` for one pair (reference path for tests).
    ///
    /// # Shapes
    /// `thetas`: `[k]`; `out`: `[d]`.
    pub fn embed_into(&self, rho: f32, thetas: &[f32], out: &mut [f32]) {
        let d = self.dist.dim();
        self.dist.eval_into(rho, out);
        let mut acc = vec![
            if self.reduction == AngleReduction::Max {
                f32::NEG_INFINITY
            } else {
                0.0
            };
            d
        ];
        let mut f = vec![0.0; d];
        for &t in thetas {
            self.angle.eval_into(t, &mut f);
            for c in 0..d {
                acc[c] = if self.reduction == AngleReduction::Max {
                    acc[c].max(f[c])
                } else {
                    acc[c] + f[c]
                };
            }
        }
        let scale = if self.reduction == AngleReduction::Max {
            1.0
        } else {
            1.0 / thetas.len().max(1) as f32
        };
        for c in 0..d {
            out[c] += acc[c] * scale;
        }
    }
}

/// Position scores without the bias term.
///
/// # Shapes
/// `qt`: `[H, n, d]` row-major -> `[H, n, n]` row-major.
pub fn fused_position_scores(
    qt: &[f32],
    heads: usize,
    g: &GeoIndices,
    tables: &GeoTables,
) -> Vec<f32> {
    let n = g.n;
    let d = tables.dist.dim();
    debug_assert_eq!(qt.len(), heads * n * d);
    let rows: Vec<Vec<f32>> = (0..n)
        .into_par_iter()
        .map(|i| row_scores(qt, heads, g, tables, i))
        .collect();
    heads_major(&rows, heads, n)
}

/// Per-row `[H, n]` score blocks -> one `[H, n, n]` row-major buffer.
pub(crate) fn heads_major(rows: &[Vec<f32>], heads: usize, n: usize) -> Vec<f32> {
    let mut scores = vec![0.0f32; heads * n * n];
    for (i, row) in rows.iter().enumerate() {
        for h in 0..heads {
            scores[(h * n + i) * n..(h * n + i + 1) * n].copy_from_slice(&row[h * n..(h + 1) * n]);
        }
    }
    scores
}

crate::avx2_dispatch! {
    fn row_scores => row_scores_impl(qt: &[f32], heads: usize, g: &GeoIndices, tables: &GeoTables, i: usize) -> Vec<f32>
}

/// `fn $name(args) -> R` that runs `$imp(args)` compiled for AVX2 when the CPU has
/// it, else the baseline build. `$imp` must be `#[inline(always)]` so its whole
/// body is compiled with the feature; the kernels use no fused multiply-add and
/// fixed 8-lane accumulators, so both builds give bit-identical results.
#[macro_export]
#[doc(hidden)]
macro_rules! avx2_dispatch {
    ($(#[$m:meta])* fn $name:ident => $imp:ident ( $($a:ident : $t:ty),* $(,)? ) -> $r:ty) => {
        $(#[$m])*
        #[allow(clippy::too_many_arguments)]
        fn $name($($a: $t),*) -> $r {
            #[cfg(target_arch = "x86_64")]
            {
                #[allow(clippy::too_many_arguments)]
                #[target_feature(enable = "avx2")]
                unsafe fn avx2($($a: $t),*) -> $r {
                    $imp($($a),*)
                }
                if std::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU supports AVX2 (checked just above).
                    return unsafe { avx2($($a),*) };
                }
            }
            $imp($($a),*)
        }
    };
}

/// `[H, n]` scores of row `i`.
///
/// Per pair: the angle reduction over `k` lerps, then `r`, then one dot product
/// per head, each a straight loop over `d` (zipped slices, 8-lane accumulators)
/// that the compiler vectorises without bounds checks.
#[inline(always)]
fn row_scores_impl(
    qt: &[f32],
    heads: usize,
    g: &GeoIndices,
    tables: &GeoTables,
    i: usize,
) -> Vec<f32> {
    let (n, k) = (g.n, g.k);
    let d = tables.dist.dim();
    let is_max = tables.reduction == AngleReduction::Max;
    let scale = if is_max { 1.0 } else { 1.0 / k.max(1) as f32 };
    let q: Vec<&[f32]> = (0..heads)
        .map(|h| &qt[(h * n + i) * d..(h * n + i + 1) * d])
        .collect();
    let mut out = vec![0.0f32; heads * n];
    let (mut reduced, mut r) = (vec![0.0f32; d], vec![0.0f32; d]);
    for j in 0..n {
        let p = i * n + j;
        reduced.fill(if is_max { f32::NEG_INFINITY } else { 0.0 });
        for &theta in &g.theta[p * k..(p + 1) * k] {
            let (blk, t) = tables.angle.lookup(theta);
            let (v, dv) = blk.split_at(d);
            if is_max {
                reduced
                    .iter_mut()
                    .zip(v)
                    .zip(dv)
                    .for_each(|((a, v), dv)| *a = a.max(v + t * dv));
            } else {
                reduced
                    .iter_mut()
                    .zip(v)
                    .zip(dv)
                    .for_each(|((a, v), dv)| *a += v + t * dv);
            }
        }
        let (blk, td) = tables.dist.lookup(g.rho[p]);
        let (v, dv) = blk.split_at(d);
        r.iter_mut()
            .zip(v)
            .zip(dv)
            .zip(&reduced)
            .for_each(|(((r, v), dv), a)| *r = v + td * dv + a * scale);
        for (h, qh) in q.iter().enumerate() {
            out[h * n + j] = dot8(qh, &r);
        }
    }
    out
}

/// `a . b` with 8 lane accumulators summed in order at the end.
#[inline(always)]
pub(crate) fn dot8(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..LANES {
            acc[l] += x[l] * y[l];
        }
    }
    for (l, (x, y)) in ra.iter().zip(rb).enumerate() {
        acc[l] += x * y;
    }
    acc.iter().sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lerp_table::LerpTable;

    #[test]
    fn kernel_matches_reference_embedding() {
        // d = 12 (not a multiple of 8) exercises the tail; 2 heads, k = 2.
        let d = 12;
        let vals = |s: f32| {
            (0..4 * d)
                .map(|e| ((e as f32) * s).sin())
                .collect::<Vec<f32>>()
        };
        for reduction in [AngleReduction::Max, AngleReduction::Mean] {
            let tables = GeoTables {
                dist: LerpTable::from_samples(0.5, d, &vals(0.3)),
                angle: LerpTable::from_samples(0.5, d, &vals(0.7)),
                reduction,
            };
            let g = GeoIndices {
                n: 2,
                k: 2,
                rho: vec![0.0, 0.7, 0.7, 0.0],
                theta: vec![0.1, 1.2, 0.4, 0.9, 1.4, 0.2, 0.0, 0.0],
            };
            let qt: Vec<f32> = (0..2 * 2 * d).map(|e| (e as f32 * 0.11).cos()).collect();
            let s = fused_position_scores(&qt, 2, &g, &tables);
            let mut r = vec![0.0; d];
            for h in 0..2 {
                for i in 0..2 {
                    for j in 0..2 {
                        let p = i * 2 + j;
                        tables.embed_into(g.rho[p], &g.theta[p * 2..p * 2 + 2], &mut r);
                        let want: f32 = qt[(h * 2 + i) * d..(h * 2 + i + 1) * d]
                            .iter()
                            .zip(&r)
                            .map(|(a, b)| a * b)
                            .sum();
                        assert!((s[(h * 2 + i) * 2 + j] - want).abs() < 1e-5);
                    }
                }
            }
        }
    }
}
