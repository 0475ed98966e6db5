//! GroupNorm over `[n, c]` point features (GeoTransformer's `GroupNorm` wrapper).
//!
//! PyTorch normalises `[1, c, n]`; here the same statistics are taken directly on
//! `[n, c]`: group `g` covers channels `g*c/G .. (g+1)*c/G` of all `n` points, biased
//! variance, `eps = 1e-5`, then a per-channel affine map.

use candle_core::{Result, Tensor};
use candle_nn::{Init, VarBuilder};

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
    ///
    /// Column sums run as `ones[1, n] x [n, c]` matmuls (candle's reductions over a
    /// non-last dimension are slow); the variance is taken two-pass, on centred values.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (n, c) = x.dims2()?;
        let g = self.num_groups;
        let cg = c / g;
        let count = (n * cg) as f64;
        let ones = Tensor::ones((1, n), x.dtype(), x.device())?;
        let group_mean = |v: &Tensor| -> Result<Tensor> {
            // [1, c] column sums -> [g, 1] group means -> [1, c] per channel.
            let s = ones.matmul(v)?.reshape((g, cg))?.sum_keepdim(1)?;
            (s / count)?.broadcast_as((g, cg))?.reshape((1, c))
        };
        let centred = x.broadcast_sub(&group_mean(x)?)?; // [n, c]
        let var = group_mean(&centred.sqr()?)?; // [1, c]
        let scale = self
            .weight
            .unsqueeze(0)?
            .broadcast_div(&(var + self.eps)?.sqrt()?)?; // [1, c]
        centred.broadcast_mul(&scale)?.broadcast_add(&self.bias)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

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
}
