//! Steps of the linear-interpolation tables of a smooth map `f: R -> R^d` sampled on a
//! uniform grid (the geometric embedding's tables, [`crate::lookup_op`]).
//!
//! Error bound: `|f(x) - lerp(x)| <= step^2 / 8 * max |f''|`. For the geometric
//! embedding `f = W emb + b`, `|f_c''| <= sum_t omega_t^2 (|W_{c,2t}| + |W_{c,2t+1}|)`
//! ([`second_derivative_bound`]); the step is chosen from that bound
//! ([`step_for_tolerance`]) so every component is within the tolerance.

use crate::embedding::omegas;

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
    fn the_step_for_a_tolerance_bounds_the_interpolation_of_a_sine() {
        let step = step_for_tolerance(1.0, 1e-5, 0.1); // f = sin, |f''| <= 1
        for i in 0..400 {
            let x = i as f32 * 0.01;
            let g = (x / step).floor();
            let t = x / step - g;
            let (a, b) = ((g * step).sin(), ((g + 1.0) * step).sin());
            let lerp = a + t * (b - a);
            assert!((lerp - x.sin()).abs() < 1.2e-5, "x = {x}");
        }
        // Clamped to [1/1024, max_step].
        assert_eq!(step_for_tolerance(1e9, 1e-5, 0.1), 1.0 / 1024.0);
        assert_eq!(step_for_tolerance(0.0, 1e-5, 0.1), 0.1);
    }

    #[test]
    fn derivative_bound_by_hand() {
        // d = 2: one frequency omega_0 = 1; row (0.5, -0.25) -> 0.75.
        assert!((second_derivative_bound(&[0.5, -0.25, 0.1, 0.1], 2) - 0.75).abs() < 1e-7);
    }
}
