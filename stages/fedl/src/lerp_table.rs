//! Linear-interpolation tables of a smooth map `f: R -> R^d`, sampled on a
//! uniform grid and stored as `[value_g, value_{g+1} - value_g]` pairs so one
//! lookup reads one contiguous `2 d` block.
//!
//! Error bound: `|f(x) - lerp(x)| <= step^2 / 8 * max |f''|`. For the geometric
//! embedding `f = W emb + b`, `|f_c''| <= sum_t omega_t^2 (|W_{c,2t}| + |W_{c,2t+1}|)`
//! ([`second_derivative_bound`]); the step is chosen from that bound
//! ([`step_for_tolerance`]) so every component is within the tolerance.

use crate::embedding::omegas;

/// `f` sampled at `x_g = g * step`, `g = 0 .. rows`.
///
/// # Shapes
/// `data`: `[rows - 1, 2, d]` (value, forward difference).
#[derive(Clone, Debug)]
pub struct LerpTable {
    step: f32,
    inv_step: f32,
    d: usize,
    segments: usize,
    data: Vec<f32>,
}

impl LerpTable {
    /// From `[rows, d]` samples (`rows >= 2`; fewer rows are padded by repetition).
    pub fn from_samples(step: f32, d: usize, values: &[f32]) -> Self {
        let rows = (values.len() / d.max(1)).max(1);
        let row = |g: usize| &values[g.min(rows - 1) * d..(g.min(rows - 1) + 1) * d];
        let segments = rows.saturating_sub(1).max(1);
        let mut data = Vec::with_capacity(segments * 2 * d);
        for g in 0..segments {
            let (a, b) = (row(g), row(g + 1));
            data.extend_from_slice(a);
            data.extend(a.iter().zip(b).map(|(x, y)| y - x));
        }
        Self {
            step,
            inv_step: 1.0 / step,
            d,
            segments,
            data,
        }
    }

    pub fn dim(&self) -> usize {
        self.d
    }

    pub fn step(&self) -> f32 {
        self.step
    }

    /// The `(value, difference)` block and the weight `t` for `x` (clamped).
    #[inline(always)]
    pub fn lookup(&self, x: f32) -> (&[f32], f32) {
        let u = (x * self.inv_step).clamp(0.0, self.segments as f32);
        let g = (u as usize).min(self.segments - 1);
        let t = u - g as f32;
        (&self.data[g * 2 * self.d..(g + 1) * 2 * self.d], t)
    }

    /// `out = f(x)`.
    pub fn eval_into(&self, x: f32, out: &mut [f32]) {
        let (blk, t) = self.lookup(x);
        let (v, dv) = blk.split_at(self.d);
        for c in 0..self.d {
            out[c] = v[c] + t * dv[c];
        }
    }
}

/// `max_c sum_t omega_t^2 (|W_{c,2t}| + |W_{c,2t+1}|)` for `W` `[d_out, d]` row-major.
pub fn second_derivative_bound(weight: &[f32], d: usize) -> f32 {
    let w2: Vec<f32> = omegas(d).iter().map(|w| w * w).collect();
    weight
        .chunks(d)
        .map(|row| {
            row.chunks(2)
                .zip(&w2)
                .map(|(p, o)| o * p.iter().map(|x| x.abs()).sum::<f32>())
                .sum::<f32>()
        })
        .fold(0.0, f32::max)
}

/// The largest step with `step^2 / 8 * bound <= tol`, clamped to `[1/1024, max_step]`.
pub fn step_for_tolerance(bound: f32, tol: f32, max_step: f32) -> f32 {
    let s = if bound > 0.0 {
        (8.0 * tol / bound).sqrt()
    } else {
        max_step
    };
    s.clamp(1.0 / 1024.0, max_step)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_on_lines_and_bounded_on_a_sine() {
        let t = LerpTable::from_samples(0.5, 2, &[0.0, 1.0, 1.0, 0.0, 2.0, -1.0]);
        let mut out = [0.0; 2];
        t.eval_into(0.75, &mut out);
        assert_eq!(out, [1.5, -0.5]);
        t.eval_into(5.0, &mut out); // clamped to x = 1
        assert_eq!(out, [2.0, -1.0]);
        let step = step_for_tolerance(1.0, 1e-5, 0.1); // f = sin, |f''| <= 1
        let xs: Vec<f32> = (0..=(4.0 / step) as usize + 1)
            .map(|g| (g as f32 * step).sin())
            .collect();
        let s = LerpTable::from_samples(step, 1, &xs);
        let mut o = [0.0];
        for i in 0..400 {
            let x = i as f32 * 0.01;
            s.eval_into(x, &mut o);
            assert!((o[0] - x.sin()).abs() < 1.2e-5, "x = {x}");
        }
    }

    #[test]
    fn derivative_bound_by_hand() {
        // d = 2: one frequency omega_0 = 1; row (0.5, -0.25) -> 0.75.
        assert!((second_derivative_bound(&[0.5, -0.25, 0.1, 0.1], 2) - 0.75).abs() < 1e-7);
    }
}
