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

/// One problem in compact form, shared by inference ([`log_optimal_transport`]) and the
/// differentiable op (`sinkhorn_candle`): the valid rows / columns with the slack last,
/// `K = exp(z - row max)` and the marginals, in `f64`.
pub(crate) struct Compact {
    /// Padded row / column index of each compact row / column (slack: `rows` / `cols`).
    pub ri: Vec<usize>,
    pub ci: Vec<usize>,
    /// Compact scores `[mr, nc]` (slack entries hold alpha).
    pub z: Vec<f64>,
    pub k: Vec<f64>,
    pub row_max: Vec<f64>,
    pub mu: Vec<f64>,
    pub nu: Vec<f64>,
    /// `ln(m + n)` (`ln 1` for an empty problem).
    pub log_total: f64,
}

impl Compact {
    /// `z(i, j)`: the padded `[rows + 1, cols + 1]` scores (slack last); `row_ok` /
    /// `col_ok`: which of the `rows` / `cols` are valid.
    pub(crate) fn new(
        rows: usize,
        cols: usize,
        row_ok: impl Fn(usize) -> bool,
        col_ok: impl Fn(usize) -> bool,
        z: impl Fn(usize, usize) -> f64,
    ) -> Self {
        let mut ri: Vec<usize> = (0..rows).filter(|&i| row_ok(i)).collect();
        let mut ci: Vec<usize> = (0..cols).filter(|&j| col_ok(j)).collect();
        let (m, n) = (ri.len(), ci.len());
        ri.push(rows);
        ci.push(cols);
        let (mr, nc) = (m + 1, n + 1);
        let mut zc = Vec::with_capacity(mr * nc);
        for &i in &ri {
            zc.extend(ci.iter().map(|&j| z(i, j)));
        }
        let total = (m + n).max(1) as f64;
        let mu = (0..mr)
            .map(|a| if a < m { 1.0 } else { n as f64 } / total)
            .collect();
        let nu = (0..nc)
            .map(|b| if b < n { 1.0 } else { m as f64 } / total)
            .collect();
        let row_max: Vec<f64> = zc
            .chunks_exact(nc)
            .map(|r| r.iter().fold(f64::NEG_INFINITY, |x, &y| x.max(y)))
            .collect();
        let k = (0..mr * nc)
            .map(|e| (zc[e] - row_max[e / nc]).exp())
            .collect();
        Compact {
            ri,
            ci,
            z: zc,
            k,
            row_max,
            mu,
            nu,
            log_total: total.ln(),
        }
    }

    /// One iteration in the scaling form: `u = mu / (K v_prev)`, then `v = nu / (K^T u)`
    /// (`col` is scratch of `nc`).
    pub(crate) fn step(&self, v_prev: &[f64], u: &mut [f64], v: &mut [f64], col: &mut [f64]) {
        let nc = self.ci.len();
        for ((ua, row), mu) in u.iter_mut().zip(self.k.chunks_exact(nc)).zip(&self.mu) {
            let s: f64 = row.iter().zip(v_prev).map(|(x, y)| x * y).sum();
            *ua = mu / s;
        }
        col.fill(0.0);
        for (row, ua) in self.k.chunks_exact(nc).zip(u.iter()) {
            for (c, x) in col.iter_mut().zip(row) {
                *c += x * ua;
            }
        }
        for ((vb, nu), c) in v.iter_mut().zip(&self.nu).zip(col.iter()) {
            *vb = nu / c;
        }
    }

    /// The log assignment at every compact entry, written through `put(i, j, value)` at
    /// its padded place: `z + ln u - row max + ln v + ln(m + n)`.
    pub(crate) fn write_log_assignment(
        &self,
        u: &[f64],
        v: &[f64],
        mut put: impl FnMut(usize, usize, f32),
    ) {
        let nc = self.ci.len();
        for (a, &i) in self.ri.iter().enumerate() {
            let lu = u[a].ln() - self.row_max[a];
            for (b, &j) in self.ci.iter().enumerate() {
                put(
                    i,
                    j,
                    (self.z[a * nc + b] + lu + v[b].ln() + self.log_total) as f32,
                );
            }
        }
    }
}

/// Log assignment `[rows + 1, cols + 1]` (slack last), `-inf` at invalid entries.
///
/// # Shapes
/// `p.scores`: `[rows, cols]` -> `[(rows + 1) * (cols + 1)]`.
pub fn log_optimal_transport(p: &OtProblem<'_>, alpha: f32, iterations: usize) -> Vec<f32> {
    let w = p.cols + 1;
    let mut out = vec![f32::NEG_INFINITY; (p.rows + 1) * w];
    let c = Compact::new(
        p.rows,
        p.cols,
        |i| p.row_mask[i],
        |j| p.col_mask[j],
        |i, j| match i < p.rows && j < p.cols {
            true => p.scores[i * p.cols + j] as f64,
            false => alpha as f64,
        },
    );
    if c.ri.len() + c.ci.len() == 2 {
        return out;
    }
    let (mut u, mut v) = (vec![0.0f64; c.ri.len()], vec![1.0f64; c.ci.len()]);
    let (mut v_next, mut col) = (v.clone(), vec![0.0f64; c.ci.len()]);
    for _ in 0..iterations {
        c.step(&v, &mut u, &mut v_next, &mut col);
        std::mem::swap(&mut v, &mut v_next);
    }
    c.write_log_assignment(&u, &v, |i, j, x| out[i * w + j] = x);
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
