//! GroupNorm over `[n, c]` point features (GeoTransformer's `GroupNorm` wrapper).
//!
//! PyTorch normalises `[1, c, n]`; here the same statistics are taken directly on
//! `[n, c]`: group `g` covers channels `g*c/G .. (g+1)*c/G` of all `n` points, biased
//! variance, `eps = 1e-5`, then a per-channel affine map. One custom op with its own
//! backward ([`crate::group_norm_op`]), with the following LeakyReLU fused where a block
//! has one.

use candle_core::{Result, Tensor};
use candle_nn::{Init, VarBuilder};

use crate::group_norm_op::group_norm;
use crate::ops::LEAKY_SLOPE;

/// Weights: `<prefix>.norm.weight [c]` (init 1), `<prefix>.norm.bias [c]` (init 0).
#[derive(Clone, Debug)]
pub struct GroupNorm {
    weight: Tensor,
    bias: Tensor,
    num_groups: usize,
    eps: f64,
}

impl GroupNorm {
    pub fn new(vb: VarBuilder, num_groups: usize, num_channels: usize) -> Result<Self> {
        if num_groups == 0 || !num_channels.is_multiple_of(num_groups) {
            candle_core::bail!(
                "GroupNorm: {num_channels} channels not divisible into {num_groups} groups"
            );
        }
        let vb = vb.pp("norm");
        let weight = vb.get_with_hints(num_channels, "weight", Init::Const(1.0))?;
        let bias = vb.get_with_hints(num_channels, "bias", Init::Const(0.0))?;
        Ok(Self {
            weight,
            bias,
            num_groups,
            eps: 1e-5,
        })
    }

    /// # Shapes
    /// `x: [n, c]` -> `[n, c]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        group_norm(x, &self.weight, &self.bias, self.num_groups, self.eps, None)
    }

    /// `LeakyReLU(GroupNorm(x))` with the backbone's slope, as one op.
    ///
    /// # Shapes
    /// `x: [n, c]` -> `[n, c]`.
    pub fn forward_leaky(&self, x: &Tensor) -> Result<Tensor> {
        let slope = Some(LEAKY_SLOPE as f32);
        group_norm(
            x,
            &self.weight,
            &self.bias,
            self.num_groups,
            self.eps,
            slope,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;
    use d3former_common::candle_ops::check::{self, values};

    #[test]
    fn matches_a_hand_computation() {
        let map = VarMap::new();
        let vb = VarBuilder::from_varmap(&map, DType::F32, &Device::Cpu);
        let gn = GroupNorm::new(vb.pp("n"), 2, 4).unwrap();
        // Group 0 = channels 0,1 over 2 points: values 1,2,3,4 -> mean 2.5, var 1.25.
        // Group 1 = channels 2,3: values 0,0,0,8 -> mean 2, var 12.
        let x = Tensor::new(&[[1f32, 2., 0., 0.], [3., 4., 0., 8.]], &Device::Cpu).unwrap();
        let y = gn.forward(&x).unwrap().to_vec2::<f32>().unwrap();
        let s0 = (1.25f32 + 1e-5).sqrt();
        let s1 = (12f32 + 1e-5).sqrt();
        let want = [
            [-1.5 / s0, -0.5 / s0, -2. / s1, -2. / s1],
            [0.5 / s0, 1.5 / s0, -2. / s1, 6. / s1],
        ];
        for (r, w) in y.iter().zip(want.iter()) {
            for (a, b) in r.iter().zip(w.iter()) {
                assert!((a - b).abs() < 1e-5, "{a} vs {b}");
            }
        }
        assert!(map.data().lock().unwrap().contains_key("n.norm.weight"));
        assert!(GroupNorm::new(vb.pp("m"), 3, 4).is_err());
    }

    /// The composition of candle ops this op replaced (column sums as matmuls).
    fn composed(x: &Tensor, w: &Tensor, b: &Tensor, g: usize, leaky: bool) -> Tensor {
        let (n, c) = x.dims2().unwrap();
        let cg = c / g;
        let count = (n * cg) as f64;
        let ones = Tensor::ones((1, n), x.dtype(), x.device()).unwrap();
        let group_mean = |v: &Tensor| -> Tensor {
            let s = ones
                .matmul(v)
                .unwrap()
                .reshape((g, cg))
                .unwrap()
                .sum_keepdim(1)
                .unwrap();
            (s / count)
                .unwrap()
                .broadcast_as((g, cg))
                .unwrap()
                .reshape((1, c))
                .unwrap()
        };
        let centred = x.broadcast_sub(&group_mean(x)).unwrap();
        let var = group_mean(&centred.sqr().unwrap());
        let scale = w
            .unsqueeze(0)
            .unwrap()
            .broadcast_div(&(var + 1e-5).unwrap().sqrt().unwrap())
            .unwrap();
        let y = centred
            .broadcast_mul(&scale)
            .unwrap()
            .broadcast_add(b)
            .unwrap();
        if leaky {
            crate::ops::leaky_relu(&y).unwrap()
        } else {
            y
        }
    }

    /// Values and the gradients of input, weight and bias against candle's autograd of
    /// the composition, with and without the LeakyReLU; and the input gradient against
    /// finite differences. (The values are never exactly zero: where a channel's output
    /// is exactly 0, LeakyReLU's derivative is a convention; this op takes the slope, as
    /// PyTorch, where candle's `maximum` splits the gradient.)
    #[test]
    fn equals_the_composition_in_value_and_all_gradients() {
        let dev = Device::Cpu;
        for (n, c, g) in [(5usize, 4usize, 2usize), (700, 32, 8), (300, 64, 32)] {
            for leaky in [false, true] {
                let x = candle_core::Var::from_vec(values(n * c, 0.37, 4.0), (n, c), &dev).unwrap();
                let w = candle_core::Var::from_vec(values(c, 0.71, 2.0), c, &dev).unwrap();
                let b = candle_core::Var::from_vec(values(c, 0.23, 1.0), c, &dev).unwrap();
                let wts = Tensor::from_vec(values(n * c, 0.61, 2.0), (n, c), &dev).unwrap();
                let slope = leaky.then_some(LEAKY_SLOPE as f32);
                let ours = group_norm(x.as_tensor(), w.as_tensor(), b.as_tensor(), g, 1e-5, slope)
                    .unwrap();
                let reference = composed(x.as_tensor(), w.as_tensor(), b.as_tensor(), g, leaky);
                let what = format!("{n}x{c}/{g} leaky {leaky}");
                let vars = [("x", &x), ("weight", &w), ("bias", &b)];
                check::same_values_and_gradients(&what, &ours, &reference, &wts, &vars, 2e-5, 1e-4);
            }
        }
        let (n, c, g) = (3usize, 4usize, 2usize);
        let w = Tensor::from_vec(values(c, 0.71, 2.0), c, &dev).unwrap();
        let b = Tensor::from_vec(values(c, 0.23, 1.0), c, &dev).unwrap();
        let wts = Tensor::from_vec(values(n * c, 0.61, 2.0), (n, c), &dev).unwrap();
        let slope = Some(LEAKY_SLOPE as f32);
        let loss = |x: &Tensor| {
            (group_norm(x, &w, &b, g, 1e-5, slope).unwrap() * &wts)
                .unwrap()
                .sum_all()
                .unwrap()
        };
        check::gradient_matches_finite_differences(
            &values(n * c, 0.37, 3.0),
            &[n, c],
            loss,
            1e-3,
            5e-3,
        );
    }
}
