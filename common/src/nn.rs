//! Two layers of every model as custom ops with their own backward: the bias of a
//! linear layer and LeakyReLU (feature `candle`).
//!
//! Composed of candle ops, both are cheap forward and expensive backward. A bias is
//! `broadcast_add`: its backward accumulates the gradient twice (a zero tensor plus the
//! gradient, for the input and for the broadcast bias) and then reduces the broadcast
//! one over the rows with candle's strided sum, one integer division per element, on one
//! thread. LeakyReLU is `maximum(x, 0.1 x)`: its backward is two comparisons, two
//! dtype casts, two multiplies, two divides and three accumulations. Measured with candle
//! 0.11 on this 2-core VM, forward + backward of `sum(y * w)`: a `[10000, 64] -> 128`
//! linear layer 30 ms with the bias, 13 ms without; `[10000, 64]` LeakyReLU 45 ms
//! against 25 ms for a plain scale.
//!
//! Both ops give the bits of the composition they replace, forward and backward: the
//! same additions in the same order (the bias gradient is the row sum in row order, as
//! candle's reduction; LeakyReLU's gradient is candle's `maximum` mask rule followed by
//! the scale's, including its halves at `x == 0`). Tests compare both against candle's
//! autograd bit for bit.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor};

use crate::candle_ops::{contiguous_f32, pool_chunks_mut};

/// Elements per task of the element-wise loops.
const CHUNK: usize = 1 << 14;

/// `x + b` over the last dimension.
#[derive(Clone, Copy, Debug)]
struct BiasAdd;

impl CustomOp2 for BiasAdd {
    fn name(&self) -> &'static str {
        "bias-add"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let c = l1.shape().dims().last().copied().unwrap_or(0);
        if l2.shape().elem_count() != c || c == 0 {
            candle_core::bail!(
                "bias-add: input {:?}, bias {:?}",
                l1.shape().dims(),
                l2.shape().dims()
            );
        }
        let x = contiguous_f32(s1, l1, "bias-add", &"input")?;
        let b = contiguous_f32(s2, l2, "bias-add", &"bias")?;
        let mut y = vec![0.0f32; x.len()];
        let rows_per_task = (CHUNK / c).max(1);
        pool_chunks_mut(&mut y, c * rows_per_task, |k, yc| {
            let xc = &x[k * c * rows_per_task..][..yc.len()];
            for (yr, xr) in yc.chunks_mut(c).zip(xc.chunks(c)) {
                for ((o, &v), &b) in yr.iter_mut().zip(xr).zip(b) {
                    *o = v + b;
                }
            }
        });
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        _x: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let _span = crate::profile::span("backward.bias_add");
        let c = b.elem_count();
        let g = grad_res.contiguous()?;
        let gs = g.flatten_all()?.to_vec1::<f32>()?;
        // Serial, in row order: candle's reduction adds in this order too (same bits);
        // it is one vectorised pass over the gradient.
        let mut db = vec![0.0f32; c];
        for row in gs.chunks_exact(c) {
            for (d, &v) in db.iter_mut().zip(row) {
                *d += v;
            }
        }
        Ok((Some(g), Some(Tensor::from_vec(db, b.shape(), b.device())?)))
    }
}

/// `x + bias` with `bias` broadcast over the rows, differentiable in both (f32; other
/// dtypes take candle's `broadcast_add`).
///
/// # Shapes
/// `x`: `[.., c]`, `bias`: `[c]` -> `[.., c]`.
pub fn bias_add(x: &Tensor, bias: &Tensor) -> Result<Tensor> {
    if x.dtype() != candle_core::DType::F32 || bias.dtype() != candle_core::DType::F32 {
        return x.broadcast_add(bias);
    }
    x.contiguous()?.apply_op2(&bias.contiguous()?, BiasAdd)
}

/// `max(x, slope x)`.
#[derive(Clone, Copy, Debug)]
struct LeakyRelu {
    slope: f32,
}

impl LeakyRelu {
    /// `slope x` as candle's `x * slope` computes it (an affine map, `x * m + 0`).
    #[inline(always)]
    fn scaled(self, x: f32) -> f32 {
        x * self.slope + 0.0
    }

    /// candle's `maximum(x, y)`.
    #[inline(always)]
    fn max(x: f32, y: f32) -> f32 {
        if x < y {
            y
        } else {
            x
        }
    }
}

impl CustomOp1 for LeakyRelu {
    fn name(&self) -> &'static str {
        "leaky-relu"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = contiguous_f32(s, l, "leaky-relu", &"input")?;
        let mut y = vec![0.0f32; x.len()];
        pool_chunks_mut(&mut y, CHUNK, |k, yc| {
            for (o, &v) in yc.iter_mut().zip(&x[k * CHUNK..]) {
                *o = Self::max(v, self.scaled(v));
            }
        });
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }

    fn bwd(&self, x: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let _span = crate::profile::span("backward.leaky_relu");
        let flat = |t: &Tensor| t.contiguous()?.flatten_all()?.to_vec1::<f32>();
        let (xs, ys, gs) = (flat(x)?, flat(res)?, flat(grad_res)?);
        let mut dx = vec![0.0f32; xs.len()];
        pool_chunks_mut(&mut dx, CHUNK, |k, dc| {
            let at = k * CHUNK;
            for (((d, &x), &y), &g) in dc.iter_mut().zip(&xs[at..]).zip(&ys[at..]).zip(&gs[at..]) {
                // candle's rule for `maximum`: masks of which argument the output equals,
                // the gradient halved where both do; then the scale's `g * slope + 0` on
                // the second argument's share, accumulated after the first's.
                let ml = f32::from(u8::from(y == x));
                let mr = f32::from(u8::from(y == self.scaled(x)));
                let lhs = ml * g / (mr + 1.0);
                let rhs = mr * g / (ml + 1.0);
                *d = (0.0 + lhs) + self.scaled(rhs);
            }
        });
        Ok(Some(Tensor::from_vec(dx, x.shape(), x.device())?))
    }
}

/// LeakyReLU, `max(x, slope x)` for `slope < 1`, differentiable (f32; other dtypes take
/// candle's `maximum`).
///
/// # Shapes
/// `x`: any -> the same.
pub fn leaky_relu(x: &Tensor, slope: f64) -> Result<Tensor> {
    if x.dtype() != candle_core::DType::F32 {
        return x.maximum(&(x * slope)?);
    }
    x.contiguous()?.apply_op1(LeakyRelu {
        slope: slope as f32,
    })
}

/// A linear layer, `x W^T + b`: candle-nn's `Linear` computes the product (without a
/// bias), [`bias_add`] adds the bias. The same weights and keys (`weight`, `bias`), the
/// same output bits.
#[derive(Clone, Debug)]
pub struct Linear {
    product: candle_nn::Linear,
    bias: Option<Tensor>,
}

impl Linear {
    /// `weight`: `[out, in]`; `bias`: `[out]`.
    pub fn new(weight: Tensor, bias: Option<Tensor>) -> Self {
        Self {
            product: candle_nn::Linear::new(weight, None),
            bias,
        }
    }

    pub fn weight(&self) -> &Tensor {
        self.product.weight()
    }

    pub fn bias(&self) -> Option<&Tensor> {
        self.bias.as_ref()
    }

    /// # Shapes
    /// `x`: `[.., in]` -> `[.., out]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = candle_core::Module::forward(&self.product, x)?;
        match &self.bias {
            None => Ok(y),
            Some(b) => bias_add(&y, b),
        }
    }
}

/// candle-nn's layer (its initialisation and keys, e.g. from `candle_nn::linear`) with the
/// bias added by [`bias_add`].
impl From<candle_nn::Linear> for Linear {
    fn from(l: candle_nn::Linear) -> Self {
        Self::new(l.weight().clone(), l.bias().cloned())
    }
}

impl candle_core::Module for Linear {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Linear::forward(self, x)
    }
}

#[cfg(test)]
mod tests {
    use candle_core::{Device, Var};

    use super::*;
    use crate::candle_ops::check::{bits, values};

    /// The gradients of `sum(y * w)`, weighting every output differently.
    fn grads(y: Tensor, w: &Tensor) -> candle_core::backprop::GradStore {
        (y * w).unwrap().sum_all().unwrap().backward().unwrap()
    }

    fn var(shape: &[usize], s: f32, a: f32) -> Var {
        let n = shape.iter().product();
        Var::from_tensor(&Tensor::from_vec(values(n, s, a), shape, &Device::Cpu).unwrap()).unwrap()
    }

    #[test]
    fn bias_add_gives_the_bits_of_broadcast_add_forward_and_backward() {
        for shape in [vec![37usize, 5], vec![3, 1000, 24], vec![1, 7]] {
            let c = *shape.last().unwrap();
            let (x, b) = (var(&shape, 0.37, 3.0), var(&[c], 0.71, 2.0));
            let w = Tensor::from_vec(
                values(x.elem_count(), 1.3, 1.0),
                shape.as_slice(),
                &Device::Cpu,
            )
            .unwrap();
            let ours = bias_add(&x, &b).unwrap();
            let theirs = x.broadcast_add(&b).unwrap();
            assert_eq!(bits(&ours), bits(&theirs), "{shape:?}: forward");
            let (g1, g2) = (grads(ours, &w), grads(theirs, &w));
            for v in [&x, &b] {
                assert_eq!(
                    bits(g1.get(v).unwrap()),
                    bits(g2.get(v).unwrap()),
                    "{shape:?}: gradient"
                );
            }
        }
    }

    #[test]
    fn leaky_relu_gives_the_bits_of_maximum_forward_and_backward() {
        // Values of both signs, exact zeros (both masks set) and a tiny subnormal.
        let mut v = values(5000, 0.53, 4.0);
        v[3] = 0.0;
        v[10] = -0.0;
        v[11] = 1e-40;
        v[12] = -1e-40;
        let x = Var::from_tensor(&Tensor::from_vec(v, (50, 100), &Device::Cpu).unwrap()).unwrap();
        let w = Tensor::from_vec(values(5000, 2.1, 1.0), (50, 100), &Device::Cpu).unwrap();
        let ours = leaky_relu(&x, 0.1).unwrap();
        let theirs = x.maximum(&(x.as_tensor() * 0.1).unwrap()).unwrap();
        assert_eq!(bits(&ours), bits(&theirs), "forward");
        let (g1, g2) = (grads(ours, &w), grads(theirs, &w));
        assert_eq!(
            bits(g1.get(&x).unwrap()),
            bits(g2.get(&x).unwrap()),
            "gradient"
        );
    }

    #[test]
    fn linear_gives_the_bits_of_candle_nn_linear() {
        use candle_nn::Module;
        let (w, b) = (var(&[6, 4], 0.9, 1.0), var(&[6], 0.3, 1.0));
        let (w, b) = (w.as_tensor().clone(), b.as_tensor().clone());
        let layers = [
            (
                Linear::new(w.clone(), Some(b.clone())),
                candle_nn::Linear::new(w.clone(), Some(b)),
            ),
            (
                Linear::new(w.clone(), None),
                candle_nn::Linear::new(w, None),
            ),
        ];
        for shape in [vec![9usize, 4], vec![2, 9, 4], vec![2, 3, 9, 4]] {
            let x = var(&shape, 1.7, 2.0);
            let mut inputs = vec![x.as_tensor().clone()];
            // A non-contiguous batch takes the broadcast product.
            if shape.len() > 2 {
                inputs.push(x.as_tensor().transpose(0, 1).unwrap());
            }
            for x in &inputs {
                for (ours, theirs) in &layers {
                    // (candle's product refuses some strided batches: so must this one.)
                    match (ours.forward(x), theirs.forward(x)) {
                        (Ok(a), Ok(b)) => assert_eq!(bits(&a), bits(&b), "{shape:?}"),
                        (a, b) => assert!(a.is_err() && b.is_err(), "{shape:?}"),
                    }
                }
            }
        }
    }
}
