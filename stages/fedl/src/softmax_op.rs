//! `softmax(scale x)` over the last dimension as one custom op with its own backward.
//!
//! candle's differentiable softmax is five ops (max, sub, exp, sum, div) and its
//! autograd about fifteen more, each a pass over an `[H, n, m]` score tensor with a
//! fresh allocation; with the attention's `1 / sqrt(c)` scale as a sixth. This op
//! makes one pass forward and one backward: `dx = scale y (g - <g, y>)` per row.
//! Rows are independent and each is computed by one thread in a fixed order, so the
//! result does not depend on the thread count.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor};
use d3former_common::candle_ops::{contiguous_f32, pool_chunks_mut};

/// Rows per task: a task of ~64 K floats amortises the scheduling.
fn rows_per_task(cols: usize) -> usize {
    (65_536 / cols.max(1)).max(1)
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
        let x = contiguous_f32(s, l, "scaled-softmax", &"input")?;
        let cols = l.shape().dims().last().copied().unwrap_or(1);
        let mut y = vec![0.0f32; x.len()];
        if cols > 0 {
            let chunk = cols * rows_per_task(cols);
            pool_chunks_mut(&mut y, chunk, |k, yc| {
                let xc = &x[k * chunk..][..yc.len()];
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
        let y = contiguous_f32(s1, l1, "scaled-softmax-grad", &"output")?;
        let g = contiguous_f32(s2, l2, "scaled-softmax-grad", &"gradient")?;
        let cols = l1.shape().dims().last().copied().unwrap_or(1);
        let mut dx = vec![0.0f32; y.len()];
        if cols > 0 {
            let chunk = cols * rows_per_task(cols);
            pool_chunks_mut(&mut dx, chunk, |k, dc| {
                let (yc, gc) = (&y[k * chunk..][..dc.len()], &g[k * chunk..][..dc.len()]);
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
    use d3former_common::candle_ops::check;

    /// Values and input gradients against candle's composed softmax under autograd.
    #[test]
    fn equals_candle_softmax_in_value_and_gradient() {
        let dev = Device::Cpu;
        for (shape, scale) in [((3usize, 5usize, 7usize), 0.17f64), ((2, 40, 300), 1.0)] {
            let len = shape.0 * shape.1 * shape.2;
            let x = Var::from_vec(check::values(len, 0.37, 6.0), shape, &dev).unwrap();
            let w = Tensor::from_vec(check::values(len, 0.61, 2.0), shape, &dev).unwrap();
            let ours = scaled_softmax(x.as_tensor(), scale).unwrap();
            let reference =
                candle_nn::ops::softmax(&(x.as_tensor() * scale).unwrap(), D::Minus1).unwrap();
            check::same_values_and_gradients(
                "softmax",
                &ours,
                &reference,
                &w,
                &[("x", &x)],
                2e-6,
                1e-5,
            );
        }
    }

    /// The gradient against central finite differences of the op itself.
    #[test]
    fn gradient_matches_finite_differences() {
        let dev = Device::Cpu;
        let w = Tensor::from_vec(check::values(12, 0.43, 1.2), (3, 4), &dev).unwrap();
        let loss = |x: &Tensor| {
            (scaled_softmax(x, 0.8).unwrap() * &w)
                .unwrap()
                .sum_all()
                .unwrap()
        };
        check::gradient_matches_finite_differences(
            &check::values(12, 0.29, 1.5),
            &[3, 4],
            loss,
            1e-2,
            2e-3,
        );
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
