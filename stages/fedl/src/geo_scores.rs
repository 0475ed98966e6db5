//! Fused position scores of geometric self-attention at inference.
//!
//! `score_p[h, i, j] = q_i^h . (W_P r_ij + b_P)^h` is rewritten as
//! `qt_i^h . r_ij + q_i^h . b_P^h` with `qt_i^h = (W_P^h)^T q_i^h` (`[d]`), and
//! `r_ij` is evaluated from the Hermite tables row by row into a `[d]` scratch
//! buffer: `O(N^2 (k + 1 + H) d)` work and `O(N d)` memory per thread instead of
//! GeoTransformer's `O(N^2 k d^2)` work and `[N, N, k, d]` memory.

use rayon::prelude::*;

use crate::embedding::GeoTables;
use crate::geometry::GeoIndices;

/// Position scores without the bias term.
///
/// # Shapes
/// `qt`: `[H, n, d]` row-major -> `[H, n, n]` row-major.
pub fn fused_position_scores(qt: &[f32], heads: usize, g: &GeoIndices, tables: &GeoTables) -> Vec<f32> {
    let (n, k) = (g.n, g.k);
    let d = tables.dist.dim();
    debug_assert_eq!(qt.len(), heads * n * d);
    // One row i at a time: [H, n] scores for that row.
    let rows: Vec<Vec<f32>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let mut r = vec![0.0f32; d];
            let mut acc = vec![0.0f32; d];
            let mut out = vec![0.0f32; heads * n];
            for j in 0..n {
                let p = i * n + j;
                tables.embed_with(g.rho[p], &g.theta[p * k..(p + 1) * k], &mut r, &mut acc);
                for h in 0..heads {
                    let q = &qt[(h * n + i) * d..(h * n + i + 1) * d];
                    out[h * n + j] = dot(q, &r);
                }
            }
            out
        })
        .collect();
    let mut scores = vec![0.0f32; heads * n * n];
    for (i, row) in rows.iter().enumerate() {
        for h in 0..heads {
            scores[(h * n + i) * n..(h * n + i + 1) * n].copy_from_slice(&row[h * n..(h + 1) * n]);
        }
    }
    scores
}

/// Dot product in 8 independent lanes (vectorises; fixed summation order).
#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0.0f32; 8];
    let chunks = a.len() / 8;
    for c in 0..chunks {
        for l in 0..8 {
            lanes[l] += a[c * 8 + l] * b[c * 8 + l];
        }
    }
    let mut s: f32 = lanes.iter().sum();
    for t in chunks * 8..a.len() {
        s += a[t] * b[t];
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dot_matches_naive() {
        let a: Vec<f32> = (0..19).map(|x| x as f32 * 0.5).collect();
        let b: Vec<f32> = (0..19).map(|x| 1.0 - x as f32 * 0.1).collect();
        let naive: f32 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
        assert!((dot(&a, &b) - naive).abs() < 1e-4);
    }
}
