//! Cubic Hermite tables of a smooth map `f: R -> R^d` (value and derivative
//! sampled on a uniform grid). The geometric embedding's `W emb(x) + b` has
//! `|f''''| <= sum |W|` (all frequencies <= 1), so the interpolation error is at
//! most `step^4 / 384 * sum |W|`: about 1.6e-8 per unit of weight at step 0.05.

use crate::config::AngleReduction;
use crate::embedding::GeoTables;

/// `f` sampled at `x_g = g * step`: `value[g]` and `deriv[g] = f'(x_g) * step`.
///
/// # Shapes
/// `value`, `deriv`: `[rows, d]`.
#[derive(Clone, Debug)]
pub struct HermiteTable {
    step: f32,
    d: usize,
    rows: usize,
    value: Vec<f32>,
    deriv: Vec<f32>,
}

impl HermiteTable {
    /// Needs `value.len() == deriv.len()`, a multiple of `d`, at least two rows.
    pub fn new(step: f32, d: usize, value: Vec<f32>, deriv: Vec<f32>) -> Self {
        let rows = value.len() / d.max(1);
        debug_assert!(rows >= 2 && value.len() == deriv.len());
        Self { step, d, rows, value, deriv }
    }

    pub fn dim(&self) -> usize {
        self.d
    }

    /// Segment index and Hermite basis weights `[h00, h10, h01, h11]` for `x`
    /// (clamped to the table).
    #[inline]
    fn basis(&self, x: f32) -> (usize, [f32; 4]) {
        let u = (x / self.step).clamp(0.0, (self.rows - 1) as f32);
        let g = (u as usize).min(self.rows - 2);
        let t = u - g as f32;
        let (t2, t3) = (t * t, t * t * t);
        (g, [2.0 * t3 - 3.0 * t2 + 1.0, t3 - 2.0 * t2 + t, -2.0 * t3 + 3.0 * t2, t3 - t2])
    }

    /// `out = f(x)`.
    #[inline]
    pub fn eval_into(&self, x: f32, out: &mut [f32]) {
        let (g, h) = self.basis(x);
        let d = self.d;
        let (v0, v1) = (&self.value[g * d..(g + 1) * d], &self.value[(g + 1) * d..(g + 2) * d]);
        let (m0, m1) = (&self.deriv[g * d..(g + 1) * d], &self.deriv[(g + 1) * d..(g + 2) * d]);
        for c in 0..d {
            out[c] = h[0] * v0[c] + h[1] * m0[c] + h[2] * v1[c] + h[3] * m1[c];
        }
    }

    /// `out = max(out, f(x))` or `out += f(x)` (for `Max` / `Mean` reductions).
    #[inline]
    fn accumulate(&self, x: f32, out: &mut [f32], reduction: AngleReduction) {
        let (g, h) = self.basis(x);
        let d = self.d;
        let (v0, v1) = (&self.value[g * d..(g + 1) * d], &self.value[(g + 1) * d..(g + 2) * d]);
        let (m0, m1) = (&self.deriv[g * d..(g + 1) * d], &self.deriv[(g + 1) * d..(g + 2) * d]);
        for c in 0..d {
            let f = h[0] * v0[c] + h[1] * m0[c] + h[2] * v1[c] + h[3] * m1[c];
            out[c] = match reduction {
                AngleReduction::Max => out[c].max(f),
                AngleReduction::Mean => out[c] + f,
            };
        }
    }
}

impl GeoTables {
    /// `out = r_ij` from one distance index and the `k` angle indices of a pair.
    ///
    /// # Shapes
    /// `thetas`: `[k]`; `out`: `[d]`.
    pub fn embed_into(&self, rho: f32, thetas: &[f32], out: &mut [f32]) {
        let mut acc = vec![0.0f32; self.dist.dim()];
        self.embed_with(rho, thetas, out, &mut acc);
    }

    /// [`Self::embed_into`] with a caller-provided scratch buffer `acc` (`[d]`).
    #[inline]
    pub fn embed_with(&self, rho: f32, thetas: &[f32], out: &mut [f32], acc: &mut [f32]) {
        let init = match self.reduction {
            AngleReduction::Max => f32::NEG_INFINITY,
            AngleReduction::Mean => 0.0,
        };
        acc.fill(init);
        for &t in thetas {
            self.angle.accumulate(t, acc, self.reduction);
        }
        self.dist.eval_into(rho, out);
        let scale = match self.reduction {
            AngleReduction::Max => 1.0,
            AngleReduction::Mean => 1.0 / thetas.len().max(1) as f32,
        };
        for (o, a) in out.iter_mut().zip(acc.iter()) {
            *o += a * scale;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_a_cubic_exactly() {
        // f(x) = x^3 - x, f'(x) = 3x^2 - 1: Hermite reproduces cubics exactly.
        let step = 0.5f32;
        let xs: Vec<f32> = (0..5).map(|g| g as f32 * step).collect();
        let value = xs.iter().map(|x| x * x * x - x).collect();
        let deriv = xs.iter().map(|x| (3.0 * x * x - 1.0) * step).collect();
        let t = HermiteTable::new(step, 1, value, deriv);
        let mut out = [0.0];
        for x in [0.0f32, 0.3, 0.77, 1.5, 1.99] {
            t.eval_into(x, &mut out);
            assert!((out[0] - (x * x * x - x)).abs() < 1e-5, "x = {x}");
        }
        t.eval_into(9.0, &mut out); // clamped to the last sample, x = 2
        assert!((out[0] - 6.0).abs() < 1e-5);
    }
}
