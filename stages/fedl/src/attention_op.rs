//! Attention weights as one op: `a = softmax(scale (q k^T + s))` per head and query row,
//! `s` an optional additive score (the position scores of geometric self-attention).
//!
//! As candle ops this was a matmul, an add, the softmax and their autograd, and candle's
//! backward adds each input's gradient into a fresh zero tensor: about ten passes over an
//! `[H, n, m]` tensor per layer beyond the arithmetic. This op makes one pass forward (the
//! content scores from candle's matmul, then `s`, the scale and the softmax per row) and,
//! backward, one pass for `ds = scale a (g - <g, a>)`, from which the query and key
//! gradients are two matmuls; only `s` (when given) gets an `[H, n, m]` gradient back.
//! Rows are independent and each is computed by one thread in a fixed order, so the
//! result does not depend on the thread count.

use candle_core::{CpuStorage, CustomOp2, CustomOp3, Device, Layout, Result, Shape, Tensor};
use d3former_common::candle_ops::{contiguous_f32, pool_chunks_mut};

/// The op's name, in its errors too.
const OP: &str = "attention-weights";

/// Rows per task: a task of ~64 K floats amortises the scheduling.
fn rows_per_task(cols: usize) -> usize {
    (65_536 / cols.max(1)).max(1)
}

/// `y = softmax(scale (e + s))` of one row, `s` absent = 0 (`scale > 0`).
fn softmax_row(e: &[f32], s: Option<&[f32]>, scale: f32, y: &mut [f32]) {
    match s {
        Some(s) => y
            .iter_mut()
            .zip(e)
            .zip(s)
            .for_each(|((y, e), s)| *y = e + s),
        None => y.copy_from_slice(e),
    }
    let max = y.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0f32;
    for o in y.iter_mut() {
        let v = ((*o - max) * scale).exp();
        *o = v;
        sum += v;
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

/// `(y, g) -> scale y (g - <g, y>)` row-wise: the score gradient of `y = softmax(scale x)`.
#[derive(Clone, Copy, Debug)]
struct SoftmaxGrad {
    scale: f32,
}

impl CustomOp2 for SoftmaxGrad {
    fn name(&self) -> &'static str {
        "softmax-grad"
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
                "softmax-grad: output {:?} and gradient {:?} differ",
                l1.shape().dims(),
                l2.shape().dims()
            );
        }
        let y = contiguous_f32(s1, l1, "softmax-grad", &"output")?;
        let g = contiguous_f32(s2, l2, "softmax-grad", &"gradient")?;
        let cols = l1.shape().dims().last().copied().unwrap_or(1);
        let mut dx = vec![0.0f32; y.len()];
        if cols > 0 {
            let chunk = cols * rows_per_task(cols);
            pool_chunks_mut(&mut dx, chunk, |t, dc| {
                let (yc, gc) = (&y[t * chunk..][..dc.len()], &g[t * chunk..][..dc.len()]);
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

/// The op: inputs `q [H, n, c]`, `k [H, m, c]` and, as the third input, `s [H, n, m]`.
#[derive(Clone, Copy, Debug)]
struct AttentionWeights {
    scale: f32,
}

impl AttentionWeights {
    /// The forward of both arities.
    fn forward(
        &self,
        (sq, lq): (&CpuStorage, &Layout),
        (sk, lk): (&CpuStorage, &Layout),
        s: Option<(&CpuStorage, &Layout)>,
    ) -> Result<(CpuStorage, Shape)> {
        let ((h, n, c), (hk, m, ck)) = (lq.shape().dims3()?, lk.shape().dims3()?);
        if h != hk || c != ck || s.is_some_and(|(_, l)| l.shape().dims() != [h, n, m]) {
            candle_core::bail!(
                "{OP}: q {:?}, k {:?}, s {:?}",
                lq.shape().dims(),
                lk.shape().dims(),
                s.map(|(_, l)| l.shape().dims().to_vec())
            );
        }
        let (q, k) = (
            contiguous_f32(sq, lq, OP, &"q")?,
            contiguous_f32(sk, lk, OP, &"k")?,
        );
        let s = match s {
            Some((st, l)) => Some(contiguous_f32(st, l, OP, &"s")?),
            None => None,
        };
        // The content scores by candle's matmul (gemm), read in place below.
        let dev = Device::Cpu;
        let (qt, kt) = (
            Tensor::from_slice(q, (h, n, c), &dev)?,
            Tensor::from_slice(k, (h, m, c), &dev)?,
        );
        let e = qt.matmul(&kt.t()?)?;
        let (storage, layout) = e.storage_and_layout();
        let e = match &*storage {
            candle_core::Storage::Cpu(cpu) => contiguous_f32(cpu, layout, OP, &"q k^T")?,
            _ => candle_core::bail!("{OP}: CPU only"),
        };
        let mut y = vec![0.0f32; h * n * m];
        if m > 0 {
            let chunk = m * rows_per_task(m);
            pool_chunks_mut(&mut y, chunk, |t, yc| {
                let at = t * chunk;
                let ec = &e[at..][..yc.len()];
                let sc = s.map(|s| &s[at..][..yc.len()]);
                for (r, (yr, er)) in yc.chunks_mut(m).zip(ec.chunks(m)).enumerate() {
                    softmax_row(er, sc.map(|s| &s[r * m..][..m]), self.scale, yr);
                }
            });
        }
        Ok((CpuStorage::F32(y), Shape::from((h, n, m))))
    }

    /// `ds = scale a (g - <g, a>)` and the query / key gradients `ds k`, `ds^T q`.
    fn backward(&self, q: &Tensor, k: &Tensor, a: &Tensor, g: &Tensor) -> Result<[Tensor; 3]> {
        let _span = d3former_common::profile::span("backward.attention");
        let ds = a.apply_op2_no_bwd(&g.contiguous()?, &SoftmaxGrad { scale: self.scale })?; // [H, n, m]
        let dq = ds.matmul(&k.detach())?;
        let dk = ds.t()?.matmul(&q.detach())?;
        Ok([dq, dk, ds])
    }
}

impl CustomOp2 for AttentionWeights {
    fn name(&self) -> &'static str {
        OP
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        self.forward((s1, l1), (s2, l2), None)
    }

    fn bwd(
        &self,
        q: &Tensor,
        k: &Tensor,
        res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let [dq, dk, _] = self.backward(q, k, res, grad_res)?;
        Ok((Some(dq), Some(dk)))
    }
}

impl CustomOp3 for AttentionWeights {
    fn name(&self) -> &'static str {
        OP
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
        self.forward((s1, l1), (s2, l2), Some((s3, l3)))
    }

    fn bwd(
        &self,
        q: &Tensor,
        k: &Tensor,
        _s: &Tensor,
        res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let [dq, dk, ds] = self.backward(q, k, res, grad_res)?;
        Ok((Some(dq), Some(dk), Some(ds)))
    }
}

/// `softmax(scale (q k^T + s))` over the keys, per head (f32, `scale > 0`); `diff = false`
/// runs the same forward without recording the graph (inference).
///
/// # Shapes
/// `q`: `[H, n, c]`, `k`: `[H, m, c]`, `s`: `[H, n, m]` -> `[H, n, m]`.
pub fn attention_weights(
    q: &Tensor,
    k: &Tensor,
    s: Option<&Tensor>,
    scale: f64,
    diff: bool,
) -> Result<Tensor> {
    if !(scale > 0.0 && scale.is_finite()) {
        candle_core::bail!("{OP}: scale {scale} must be positive and finite");
    }
    let op = AttentionWeights {
        scale: scale as f32,
    };
    let (q, k) = (q.contiguous()?, k.contiguous()?);
    match (s.map(Tensor::contiguous).transpose()?, diff) {
        (Some(s), true) => q.apply_op3(&k, &s, op),
        (Some(s), false) => q.apply_op3_no_bwd(&k, &s, &op),
        (None, true) => q.apply_op2(&k, op),
        (None, false) => q.apply_op2_no_bwd(&k, &op),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Var, D};
    use d3former_common::candle_ops::check;

    /// The composition the op replaces: candle's matmul, add and softmax under autograd.
    fn reference(q: &Tensor, k: &Tensor, s: Option<&Tensor>, scale: f64) -> Tensor {
        let e = q.matmul(&k.t().unwrap()).unwrap();
        let x = match s {
            Some(s) => (e + s).unwrap(),
            None => e,
        };
        candle_nn::ops::softmax(&(x * scale).unwrap(), D::Minus1).unwrap()
    }

    #[test]
    fn equals_the_candle_composition_in_value_and_gradient() {
        let dev = Device::Cpu;
        for ((h, n, m, c), with_s) in [
            ((1, 3, 5, 2), true),
            ((4, 37, 61, 8), true),
            ((2, 20, 9, 4), false),
        ] {
            let q = Var::from_vec(check::values(h * n * c, 0.31, 1.5), (h, n, c), &dev).unwrap();
            let k = Var::from_vec(check::values(h * m * c, 0.53, 1.5), (h, m, c), &dev).unwrap();
            let s = Var::from_vec(check::values(h * n * m, 0.71, 3.0), (h, n, m), &dev).unwrap();
            let w = Tensor::from_vec(check::values(h * n * m, 0.19, 2.0), (h, n, m), &dev).unwrap();
            let s_in = with_s.then(|| s.as_tensor());
            let scale = 1.0 / (c as f64).sqrt();
            let ours = attention_weights(q.as_tensor(), k.as_tensor(), s_in, scale, true).unwrap();
            let theirs = reference(q.as_tensor(), k.as_tensor(), s_in, scale);
            let mut vars = vec![("q", &q), ("k", &k)];
            if with_s {
                vars.push(("s", &s));
            }
            check::same_values_and_gradients("attention", &ours, &theirs, &w, &vars, 2e-6, 1e-5);
            // Inference runs the same forward: the same bits.
            let inference =
                attention_weights(q.as_tensor(), k.as_tensor(), s_in, scale, false).unwrap();
            assert_eq!(check::max_abs_diff(&ours, &inference), 0.0);
        }
    }

    /// The query gradient against central finite differences of the op itself.
    #[test]
    fn gradient_matches_finite_differences() {
        let dev = Device::Cpu;
        let (h, n, m, c) = (2, 3, 4, 2);
        let k = Tensor::from_vec(check::values(h * m * c, 0.47, 1.0), (h, m, c), &dev).unwrap();
        let s = Tensor::from_vec(check::values(h * n * m, 0.23, 1.0), (h, n, m), &dev).unwrap();
        let w = Tensor::from_vec(check::values(h * n * m, 0.67, 1.2), (h, n, m), &dev).unwrap();
        let loss = |q: &Tensor| {
            (attention_weights(q, &k, Some(&s), 0.7, true).unwrap() * &w)
                .unwrap()
                .sum_all()
                .unwrap()
        };
        check::gradient_matches_finite_differences(
            &check::values(h * n * c, 0.29, 1.5),
            &[h, n, c],
            loss,
            1e-2,
            2e-3,
        );
    }

    #[test]
    fn bad_shapes_and_scales_are_errors() {
        let dev = Device::Cpu;
        let q = Tensor::zeros((2, 3, 4), candle_core::DType::F32, &dev).unwrap();
        let k = Tensor::zeros((2, 5, 4), candle_core::DType::F32, &dev).unwrap();
        let bad_s = Tensor::zeros((2, 3, 4), candle_core::DType::F32, &dev).unwrap();
        assert!(attention_weights(&q, &k, Some(&bad_s), 1.0, false).is_err());
        assert!(attention_weights(&q, &k.narrow(2, 0, 3).unwrap(), None, 1.0, false).is_err());
        assert!(attention_weights(&q, &k, None, 0.0, false).is_err());
        let rows = attention_weights(&q, &k, None, 1.0, false).unwrap();
        let sums = rows.sum(D::Minus1).unwrap().flatten_all().unwrap();
        for v in sums.to_vec1::<f32>().unwrap() {
            assert!((v - 1.0).abs() < 1e-6);
        }
    }
}
