//! LayerNorm over the last dimension as one custom op with its own backward.
//!
//! The composition of candle ops (mean, sub, sqr, mean, add, sqrt, div, mul, add) is
//! nine ops forward and about twenty backward, each with its own allocation and
//! thread-pool round trip; FEDL runs 36 of them per training step. Here: one pass
//! forward, one backward. Per row, with `xh = (x - mean) / sqrt(var + eps)`:
//!
//! ```text
//! y  = xh w + b
//! dx = (dxh - mean(dxh) - xh mean(dxh xh)) / sqrt(var + eps),  dxh = dy w
//! dw = sum_rows dy xh,   db = sum_rows dy
//! ```
//!
//! Rows are independent (one thread each, fixed order); `dw` and `db` are summed over
//! rows serially in row order, so the result does not depend on the thread count.

use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};
use d3former_common::candle_ops::{contiguous_f32, pool_chunks_mut};

/// `(mean, 1 / sqrt(var + eps))` of one row (biased variance, as PyTorch).
fn moments(x: &[f32], eps: f32) -> (f32, f32) {
    let d = x.len().max(1) as f32;
    let mean = x.iter().sum::<f32>() / d;
    let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d;
    (mean, 1.0 / (var + eps).sqrt())
}

/// Rows per task (rows are short: `d` = 128-256).
const ROWS_PER_TASK: usize = 64;

#[derive(Clone, Copy, Debug)]
struct LayerNorm {
    eps: f32,
}

impl CustomOp3 for LayerNorm {
    fn name(&self) -> &'static str {
        "layer-norm"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let d = l1.shape().dims().last().copied().unwrap_or(0);
        if l2.shape().elem_count() != d || l3.shape().elem_count() != d || d == 0 {
            candle_core::bail!(
                "layer-norm: input {:?}, weight {:?}, bias {:?}",
                l1.shape().dims(),
                l2.shape().dims(),
                l3.shape().dims()
            );
        }
        let x = contiguous_f32(s1, l1, "layer-norm", &"input")?;
        let w = contiguous_f32(s2, l2, "layer-norm", &"weight")?;
        let b = contiguous_f32(s3, l3, "layer-norm", &"bias")?;
        let mut y = vec![0.0f32; x.len()];
        pool_chunks_mut(&mut y, d * ROWS_PER_TASK, |k, yc| {
            let xc = &x[k * d * ROWS_PER_TASK..][..yc.len()];
            for (yr, xr) in yc.chunks_mut(d).zip(xc.chunks(d)) {
                let (mean, rstd) = moments(xr, self.eps);
                for (((o, &v), &w), &b) in yr.iter_mut().zip(xr).zip(w).zip(b) {
                    *o = (v - mean) * rstd * w + b;
                }
            }
        });
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let _span = d3former_common::profile::span("backward.layer_norm");
        let d = w.elem_count();
        let xs = x.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let ws = w.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let gs = grad_res.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        // Per row (mean, 1 / std), once for both passes below.
        let rows: Vec<(f32, f32)> = xs.chunks(d).map(|r| moments(r, self.eps)).collect();
        let mut dx = vec![0.0f32; xs.len()];
        pool_chunks_mut(&mut dx, d * ROWS_PER_TASK, |k, dc| {
            let off = k * d * ROWS_PER_TASK;
            let (xc, gc) = (&xs[off..][..dc.len()], &gs[off..][..dc.len()]);
            let mut dxh = vec![0.0f32; d];
            let stats = &rows[off / d..];
            for (((dr, xr), gr), &(mean, rstd)) in dc
                .chunks_mut(d)
                .zip(xc.chunks(d))
                .zip(gc.chunks(d))
                .zip(stats)
            {
                let (mut m1, mut m2) = (0.0f32, 0.0f32);
                for (((h, &g), &w), &v) in dxh.iter_mut().zip(gr).zip(&ws).zip(xr) {
                    *h = g * w;
                    m1 += *h;
                    m2 += *h * (v - mean) * rstd;
                }
                let (m1, m2) = (m1 / d as f32, m2 / d as f32);
                for ((o, &h), &v) in dr.iter_mut().zip(&dxh).zip(xr) {
                    *o = (h - m1 - (v - mean) * rstd * m2) * rstd;
                }
            }
        });
        let (mut dw, mut db) = (vec![0.0f32; d], vec![0.0f32; d]);
        for ((xr, gr), &(mean, rstd)) in xs.chunks(d).zip(gs.chunks(d)).zip(&rows) {
            for (((dw, db), &g), &v) in dw.iter_mut().zip(db.iter_mut()).zip(gr).zip(xr) {
                *dw += g * (v - mean) * rstd;
                *db += g;
            }
        }
        let dev = x.device();
        Ok((
            Some(Tensor::from_vec(dx, x.shape(), dev)?),
            Some(Tensor::from_vec(dw, w.shape(), dev)?),
            Some(Tensor::from_vec(db, w.shape(), dev)?),
        ))
    }
}

/// LayerNorm of `x` over its last dimension with `weight` and `bias` (`[d]` each),
/// differentiable in all three (f32).
///
/// # Shapes
/// `x`: `[.., d]` -> `[.., d]`.
pub fn layer_norm(x: &Tensor, weight: &Tensor, bias: &Tensor, eps: f64) -> Result<Tensor> {
    x.contiguous()?.apply_op3(
        &weight.contiguous()?,
        &bias.contiguous()?,
        LayerNorm { eps: eps as f32 },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var, D};
    use d3former_common::candle_ops::check;

    /// The composed reference (as `Norm::forward` did before this op).
    fn composed(x: &Tensor, w: &Tensor, b: &Tensor, eps: f64) -> Tensor {
        let mean = x.mean_keepdim(D::Minus1).unwrap();
        let xc = x.broadcast_sub(&mean).unwrap();
        let var = xc.sqr().unwrap().mean_keepdim(D::Minus1).unwrap();
        xc.broadcast_div(&(var + eps).unwrap().sqrt().unwrap())
            .unwrap()
            .broadcast_mul(w)
            .unwrap()
            .broadcast_add(b)
            .unwrap()
    }

    /// Values and the gradients of input, weight and bias against candle's autograd of
    /// the composition.
    #[test]
    fn equals_the_composition_in_value_and_all_gradients() {
        let dev = Device::Cpu;
        for (rows, d) in [(3usize, 5usize), (150, 128)] {
            let x = Var::from_vec(check::values(rows * d, 0.37, 4.0), (rows, d), &dev).unwrap();
            let w = Var::from_vec(check::values(d, 0.71, 2.0), d, &dev).unwrap();
            let b = Var::from_vec(check::values(d, 0.23, 1.0), d, &dev).unwrap();
            let wts =
                Tensor::from_vec(check::values(rows * d, 0.61, 2.0), (rows, d), &dev).unwrap();
            let ours = layer_norm(x.as_tensor(), w.as_tensor(), b.as_tensor(), 1e-5).unwrap();
            let reference = composed(x.as_tensor(), w.as_tensor(), b.as_tensor(), 1e-5);
            let vars = [("x", &x), ("weight", &w), ("bias", &b)];
            check::same_values_and_gradients(
                "layer norm",
                &ours,
                &reference,
                &wts,
                &vars,
                1e-5,
                2e-5,
            );
        }
    }

    /// The input gradient against central finite differences of the op itself.
    #[test]
    fn input_gradient_matches_finite_differences() {
        let dev = Device::Cpu;
        let (rows, d) = (2, 6);
        let w = Tensor::from_vec(check::values(d, 0.71, 2.0), d, &dev).unwrap();
        let b = Tensor::from_vec(check::values(d, 0.23, 1.0), d, &dev).unwrap();
        let wts = Tensor::from_vec(check::values(rows * d, 0.61, 2.0), (rows, d), &dev).unwrap();
        let loss = |x: &Tensor| {
            (layer_norm(x, &w, &b, 1e-5).unwrap() * &wts)
                .unwrap()
                .sum_all()
                .unwrap()
        };
        let x0 = check::values(rows * d, 0.37, 3.0);
        check::gradient_matches_finite_differences(&x0, &[rows, d], loss, 1e-2, 3e-3);
    }

    #[test]
    fn mismatched_weight_is_an_error() {
        let dev = Device::Cpu;
        let x = Tensor::zeros((2, 4), candle_core::DType::F32, &dev).unwrap();
        let w = Tensor::ones(3, candle_core::DType::F32, &dev).unwrap();
        assert!(layer_norm(&x, &w, &w, 1e-5).is_err());
    }
}
