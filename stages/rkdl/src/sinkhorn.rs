//! GeoTransformer's learnable-slack optimal transport, fused for inference.
//!
//! For one patch pair with `m` valid rows and `n` valid columns, the scores are
//! padded with a slack row and column holding the learnable `alpha`; marginals
//! `mu = [1,..,1, n] / (m + n)`, `nu = [1,..,1, m] / (m + n)`; 100 log-domain
//! Sinkhorn iterations `u = log mu - LSE_j(Z + v)`, `v = log nu - LSE_i(Z + u)`;
//! output `Z + u + v + log(m + n)` (each valid row / column sums to 1 after exp).
//!
//! The iterates are computed in the equivalent scaling form, `a = exp(u + M)`,
//! `b = exp(v)` with `K = exp(Z - M)` (`M` the row maxima), in `f64`: the same
//! sequence of iterates with one `exp` per entry instead of one per entry and
//! iteration. Padded (invalid) rows / columns are left out, which is exactly what
//! GeoTransformer's `-1e12` fill amounts to for the valid entries.

use rayon::prelude::*;

/// One patch pair: `[rows, cols]` scores with validity masks.
#[derive(Clone, Copy, Debug)]
pub struct OtProblem<'a> {
    pub scores: &'a [f32],
    pub rows: usize,
    pub cols: usize,
    pub row_mask: &'a [bool],
    pub col_mask: &'a [bool],
}

/// Log assignment `[rows + 1, cols + 1]` (slack last), `-inf` at invalid entries.
///
/// # Shapes
/// `p.scores`: `[rows, cols]` -> `[(rows + 1) * (cols + 1)]`.
pub fn log_optimal_transport(p: &OtProblem<'_>, alpha: f32, iterations: usize) -> Vec<f32> {
    let ri: Vec<usize> = (0..p.rows).filter(|&i| p.row_mask[i]).collect();
    let ci: Vec<usize> = (0..p.cols).filter(|&j| p.col_mask[j]).collect();
    let (m, n) = (ri.len(), ci.len());
    let w = p.cols + 1;
    let mut out = vec![f32::NEG_INFINITY; (p.rows + 1) * w];
    if m + n == 0 {
        return out;
    }
    // Compact padded score matrix [m + 1, n + 1] in f64.
    let (mr, nc) = (m + 1, n + 1);
    let mut z = vec![alpha as f64; mr * nc];
    for (a, &i) in ri.iter().enumerate() {
        for (b, &j) in ci.iter().enumerate() {
            z[a * nc + b] = p.scores[i * p.cols + j] as f64;
        }
    }
    let total = (m + n) as f64;
    let mu: Vec<f64> = (0..mr)
        .map(|a| if a < m { 1.0 } else { n as f64 } / total)
        .collect();
    let nu: Vec<f64> = (0..nc)
        .map(|b| if b < n { 1.0 } else { m as f64 } / total)
        .collect();
    let row_max: Vec<f64> = (0..mr)
        .map(|a| {
            z[a * nc..(a + 1) * nc]
                .iter()
                .fold(f64::NEG_INFINITY, |x, &y| x.max(y))
        })
        .collect();
    let k: Vec<f64> = (0..mr * nc)
        .map(|e| (z[e] - row_max[e / nc]).exp())
        .collect();
    let mut ua = vec![0.0f64; mr];
    let mut vb = vec![1.0f64; nc];
    let mut col_acc = vec![0.0f64; nc];
    for _ in 0..iterations {
        for a in 0..mr {
            let row = &k[a * nc..(a + 1) * nc];
            let s: f64 = row.iter().zip(&vb).map(|(x, y)| x * y).sum();
            ua[a] = mu[a] / s;
        }
        col_acc.fill(0.0);
        for a in 0..mr {
            let row = &k[a * nc..(a + 1) * nc];
            for (c, x) in col_acc.iter_mut().zip(row) {
                *c += x * ua[a];
            }
        }
        for b in 0..nc {
            vb[b] = nu[b] / col_acc[b];
        }
    }
    let log_total = total.ln();
    let place = |a: usize| if a < m { ri[a] } else { p.rows };
    let place_c = |b: usize| if b < n { ci[b] } else { p.cols };
    for a in 0..mr {
        let lu = ua[a].ln() - row_max[a];
        for b in 0..nc {
            out[place(a) * w + place_c(b)] = (z[a * nc + b] + lu + vb[b].ln() + log_total) as f32;
        }
    }
    out
}

/// [`log_optimal_transport`] over a batch, in parallel (one task per problem;
/// results do not depend on scheduling).
pub fn log_optimal_transport_batch(
    problems: &[OtProblem<'_>],
    alpha: f32,
    iterations: usize,
) -> Vec<Vec<f32>> {
    problems
        .par_iter()
        .map(|p| log_optimal_transport(p, alpha, iterations))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_and_columns_sum_to_the_marginals() {
        let scores: Vec<f32> = (0..12).map(|x| ((x * 7) % 5) as f32 * 0.8 - 1.0).collect(); // [3, 4]
        let rm = [true, true, false];
        let cm = [true, false, true, true];
        let p = OtProblem {
            scores: &scores,
            rows: 3,
            cols: 4,
            row_mask: &rm,
            col_mask: &cm,
        };
        let out = log_optimal_transport(&p, 1.0, 100);
        let e = |i: usize, j: usize| (out[i * 5 + j] as f64).exp();
        // Valid rows sum to 1 over valid columns + slack; the slack row to n = 3.
        for i in [0, 1] {
            let s: f64 = [0, 2, 3, 4].iter().map(|&j| e(i, j)).sum();
            assert!((s - 1.0).abs() < 1e-5, "row {i}: {s}");
        }
        let slack: f64 = [0, 2, 3, 4].iter().map(|&j| e(3, j)).sum();
        assert!((slack - 3.0).abs() < 1e-4);
        for j in [0, 2, 3] {
            let s: f64 = [0, 1, 3].iter().map(|&i| e(i, j)).sum();
            assert!((s - 1.0).abs() < 1e-4, "col {j}: {s}");
        }
        assert_eq!(out[2 * 5], f32::NEG_INFINITY); // invalid row
        assert_eq!(out[1], f32::NEG_INFINITY); // invalid column
    }

    #[test]
    fn strong_diagonal_is_matched() {
        let scores = [5.0f32, 0.0, 0.0, 5.0];
        let mask = [true, true];
        let p = OtProblem {
            scores: &scores,
            rows: 2,
            cols: 2,
            row_mask: &mask,
            col_mask: &mask,
        };
        let out = log_optimal_transport(&p, 1.0, 100);
        let e: Vec<f32> = out.iter().map(|x| x.exp()).collect();
        assert!(e[0] > 0.8 && e[1] < 0.01 && e[4] > 0.8, "{e:?}");
    }
}
