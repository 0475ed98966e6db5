//! `softmax(scale x)` over the last dimension as one custom op with its own backward.
//!
//! candle's differentiable softmax is five ops (max, sub, exp, sum, div) and its
//! autograd about fifteen more, each a pass over an `[H, n, m]` score tensor with a
//! fresh allocation; with the attention's `1 / sqrt(c)` scale as a sixth. This op
//! makes one pass forward and one backward: `dx = scale y (g - <g, y>)` per row.
//! Rows are independent and each is computed by one thread in a fixed order, so the
//! result does not depend on the thread count.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

/// Rows per rayon task: a task of ~64 K floats amortises the scheduling.
fn rows_per_task(cols: usize) -> usize {
    (65_536 / cols.max(1)).max(1)
}

fn contiguous<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> Result<&'a [f32]> {
    let data = s.as_slice::<f32>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!("scaled-softmax: {what} must be contiguous"),
    }
}

/// `y = softmax(scale x)` of one row (`scale > 0`, so the max of `scale x` is at the
/// max of `x`).
fn softmax_row(x: &[f32], scale: f32, y: &mut [f32]) {
    let max = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0f32;
    for (o, &v) in y.iter_mut().zip(x) {
        let e = ((v - max) * scale).exp();
        *o = e;
        sum += e;
    }
    let inv = 1.0 / sum;
    y.iter_mut().for_each(|o| *o *= inv);
}

/// `dx = scale y (g - <g, y>)` of one row.
fn softmax_grad_row(y: &[f32], g: &[f32], scale: f32, dx: &mut [f32]) {
    let dot: f32 = y.iter().zip(g).map(|(a, b)| a * b).sum();
    for ((o, &a), &b) in dx.iter_mut().zip(y).zip(g) {
        *o = scale * a * (b - dot);
    }
}

/// The forward op; its backward is [`ScaledSoftmaxGrad`].
#[derive(Clone, Copy, Debug)]
struct ScaledSoftmax {
    scale: f32,
}

impl CustomOp1 for ScaledSoftmax {
    fn name(&self) -> &'static str {
        "scaled-softmax"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = contiguous(s, l, "input")?;
        let cols = l.shape().dims().last().copied().unwrap_or(1);
        let mut y = vec![0.0f32; x.len()];
        if cols > 0 {
            let chunk = cols * rows_per_task(cols);
            y.par_chunks_mut(chunk)
                .zip(x.par_chunks(chunk))
                .for_each(|(yc, xc)| {
                    for (yr, xr) in yc.chunks_mut(cols).zip(xc.chunks(cols)) {
                        softmax_row(xr, self.scale, yr);
                    }
                });
        }
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }

    fn bwd(&self, _x: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let _span = d3former_common::profile::span("backward.softmax");
        let g = grad_res.contiguous()?;
        Ok(Some(res.apply_op2_no_bwd(
            &g,
            &ScaledSoftmaxGrad { scale: self.scale },
        )?))
    }
}

/// `(y, g) -> scale y (g - <g, y>)` row-wise: the input gradient of [`ScaledSoftmax`].
#[derive(Clone, Copy, Debug)]
struct ScaledSoftmaxGrad {
    scale: f32,
}

impl CustomOp2 for ScaledSoftmaxGrad {
    fn name(&self) -> &'static str {
        "scaled-softmax-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        if l1.shape() != l2.shape() {
            candle_core::bail!(
                "scaled-softmax-grad: output {:?} and gradient {:?} differ",
                l1.shape().dims(),
                l2.shape().dims()
            );
        }
        let (y, g) = (
            contiguous(s1, l1, "output")?,
            contiguous(s2, l2, "gradient")?,
        );
        let cols = l1.shape().dims().last().copied().unwrap_or(1);
        let mut dx = vec![0.0f32; y.len()];
        if cols > 0 {
            let chunk = cols * rows_per_task(cols);
            dx.par_chunks_mut(chunk)
                .zip(y.par_chunks(chunk).zip(g.par_chunks(chunk)))
                .for_each(|(dc, (yc, gc))| {
                    for ((dr, yr), gr) in dc
                        .chunks_mut(cols)
                        .zip(yc.chunks(cols))
                        .zip(gc.chunks(cols))
                    {
                        softmax_grad_row(yr, gr, self.scale, dr);
                    }
                });
        }
        Ok((CpuStorage::F32(dx), l1.shape().clone()))
    }
}

/// `softmax(scale x)` over the last dimension, differentiable (f32, `scale > 0`).
///
/// # Shapes
/// `x`: `[.., m]` -> `[.., m]`.
pub fn scaled_softmax(x: &Tensor, scale: f64) -> Result<Tensor> {
    if !(scale > 0.0 && scale.is_finite()) {
        candle_core::bail!("scaled-softmax: scale {scale} must be positive and finite");
    }
    x.contiguous()?.apply_op1(ScaledSoftmax {
        scale: scale as f32,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var, D};

    /// Values and input gradients against candle's composed softmax under autograd,
    /// with a loss that weights every output differently (a plain sum would have a
    /// zero gradient).
    #[test]
    fn equals_candle_softmax_in_value_and_gradient() {
        let dev = Device::Cpu;
        for (shape, scale) in [((3usize, 5usize, 7usize), 0.17f64), ((2, 40, 300), 1.0)] {
            let len = shape.0 * shape.1 * shape.2;
            // Fixed pseudo-random values (a failure must reproduce).
            let vals = |s: f32, a: f32| {
                (0..len)
                    .map(|e| ((e as f32 * s).sin() * 43758.5).fract() * a)
                    .collect::<Vec<f32>>()
            };
            let x = Var::from_vec(vals(0.37, 6.0), shape, &dev).unwrap();
            let w = Tensor::from_vec(vals(0.61, 2.0), shape, &dev).unwrap();
            let ours = scaled_softmax(x.as_tensor(), scale).unwrap();
            let reference =
                candle_nn::ops::softmax(&(x.as_tensor() * scale).unwrap(), D::Minus1).unwrap();
            let max_diff = |a: &Tensor, b: &Tensor| {
                (a - b)
                    .unwrap()
                    .abs()
                    .unwrap()
                    .max_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap()
            };
            let d = max_diff(&ours, &reference);
            assert!(d < 2e-6, "values differ by {d}");
            let g_ours = (&ours * &w).unwrap().sum_all().unwrap().backward().unwrap();
            let g_ref = (&reference * &w)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let (a, b) = (g_ours.get(&x).unwrap(), g_ref.get(&x).unwrap());
            let scale_of = b
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(scale_of > 1e-3, "the test's gradient is degenerate");
            assert!(
                max_diff(a, b) < 1e-5 * scale_of.max(1.0),
                "{}",
                max_diff(a, b)
            );
        }
    }

    /// The gradient against central finite differences of the op itself.
    #[test]
    fn gradient_matches_finite_differences() {
        let dev = Device::Cpu;
        let x0: Vec<f32> = (0..12).map(|i| ((i * 7 % 5) as f32 - 2.0) * 0.6).collect();
        let w: Vec<f32> = (0..12).map(|i| ((i * 3 % 7) as f32 - 3.0) * 0.4).collect();
        let wt = Tensor::from_vec(w, (3, 4), &dev).unwrap();
        let loss = |x: &Tensor| -> f64 {
            (scaled_softmax(x, 0.8).unwrap() * &wt)
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap() as f64
        };
        let x = Var::from_vec(x0.clone(), (3, 4), &dev).unwrap();
        let g = (scaled_softmax(x.as_tensor(), 0.8).unwrap() * &wt)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let g = g
            .get(&x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let h = 1e-2f32;
        for i in 0..12 {
            let mut p = x0.clone();
            p[i] += h;
            let mut m = x0.clone();
            m[i] -= h;
            let fd = (loss(&Tensor::from_vec(p, (3, 4), &dev).unwrap())
                - loss(&Tensor::from_vec(m, (3, 4), &dev).unwrap()))
                / (2.0 * h as f64);
            assert!((fd - g[i] as f64).abs() < 2e-3, "{i}: fd {fd} vs {}", g[i]);
        }
    }

    #[test]
    fn rows_sum_to_one_and_bad_scales_are_errors() {
        let dev = Device::Cpu;
        let x = Tensor::new(&[[1000.0f32, 999.0, -1000.0], [0.0, 0.0, 0.0]], &dev).unwrap();
        let y = scaled_softmax(&x, 2.0).unwrap().to_vec2::<f32>().unwrap();
        for row in &y {
            assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        }
        assert!((y[1][0] - 1.0 / 3.0).abs() < 1e-6);
        assert!(scaled_softmax(&x, 0.0).is_err());
        assert!(scaled_softmax(&x, f64::NAN).is_err());
    }
}
