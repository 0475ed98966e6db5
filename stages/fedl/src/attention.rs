//! Building blocks shared by the FEDL layers: LayerNorm, multi-head projections
//! and the feed-forward output block (GeoTransformer's `AttentionOutput`).
//!
//! `diff = true` selects the differentiable paths (custom ops with their own backward,
//! or compositions of candle ops); `false` the inference kernels: candle's fused
//! LayerNorm (no backward pass), the attention weights' op without its graph.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;
use d3former_common::nn::Linear;

use crate::attention_op::attention_weights;
use crate::layer_norm_op::layer_norm;

/// `nn.Linear` with PyTorch's default initialisation: weight and bias uniform in
/// `±1 / sqrt(in_dim)` (weight std `1 / sqrt(3 in_dim)`). candle_nn's `linear` draws
/// the weight Kaiming-normal (std `sqrt(2 / in_dim)`, 2.45x larger): measured on
/// the superpoints of a synthetic training pair, that makes the random FEDL's
/// attention nearly one-hot and its output features equidistant (nearest-neighbour
/// correspondence precision 4 / 707, chance level; 98 / 707 with this init), and
/// training then sat at a constant circle loss.
pub fn torch_linear(in_dim: usize, out_dim: usize, vb: VarBuilder) -> Result<Linear> {
    let bound = 1.0 / (in_dim.max(1) as f64).sqrt();
    let init = candle_nn::Init::Uniform {
        lo: -bound,
        up: bound,
    };
    let weight = vb.get_with_hints((out_dim, in_dim), "weight", init)?;
    Ok(Linear::new(
        weight,
        Some(vb.get_with_hints(out_dim, "bias", init)?),
    ))
}

/// PyTorch-style LayerNorm (`weight`, `bias`).
#[derive(Clone, Debug)]
pub struct Norm {
    weight: Tensor,
    bias: Tensor,
    eps: f64,
}

impl Norm {
    pub fn new(vb: VarBuilder, d: usize, eps: f64) -> Result<Self> {
        let weight = vb.get_with_hints(d, "weight", candle_nn::Init::Const(1.0))?;
        let bias = vb.get_with_hints(d, "bias", candle_nn::Init::Const(0.0))?;
        Ok(Self { weight, bias, eps })
    }

    /// # Shapes
    /// `x`: `[.., d]` -> `[.., d]`.
    pub fn forward(&self, x: &Tensor, diff: bool) -> Result<Tensor> {
        if !diff {
            return candle_nn::ops::layer_norm(
                &x.contiguous()?,
                &self.weight,
                &self.bias,
                self.eps as f32,
            );
        }
        layer_norm(x, &self.weight, &self.bias, self.eps)
    }
}

/// `[n, H * c]` -> `[H, n, c]`.
pub fn split_heads(x: &Tensor, heads: usize) -> Result<Tensor> {
    let (n, d) = x.dims2()?;
    x.reshape((n, heads, d / heads))?
        .transpose(0, 1)?
        .contiguous()
}

/// `[H, n, c]` -> `[n, H * c]`.
pub fn merge_heads(x: &Tensor) -> Result<Tensor> {
    let (h, n, c) = x.dims3()?;
    x.transpose(0, 1)?.contiguous()?.reshape((n, h * c))
}

/// The query / key / value projections (`proj_q`, `proj_k`, `proj_v`).
#[derive(Clone, Debug)]
pub struct QkvProj {
    pub proj_q: Linear,
    pub proj_k: Linear,
    pub proj_v: Linear,
    pub heads: usize,
}

impl QkvProj {
    pub fn new(vb: VarBuilder, d: usize, heads: usize) -> Result<Self> {
        Ok(Self {
            proj_q: torch_linear(d, d, vb.pp("proj_q"))?,
            proj_k: torch_linear(d, d, vb.pp("proj_k"))?,
            proj_v: torch_linear(d, d, vb.pp("proj_v"))?,
            heads,
        })
    }

    /// Queries, keys and values split into heads.
    ///
    /// # Shapes
    /// `x`: `[n, d]`, `mem`: `[m, d]` -> `q [H, n, c]`, `k [H, m, c]`, `v [H, m, c]`.
    pub fn heads(&self, x: &Tensor, mem: &Tensor) -> Result<(Tensor, Tensor, Tensor)> {
        let q = split_heads(&self.proj_q.forward(x)?, self.heads)?;
        let k = split_heads(&self.proj_k.forward(mem)?, self.heads)?;
        let v = split_heads(&self.proj_v.forward(mem)?, self.heads)?;
        Ok((q, k, v))
    }

    /// Full attention `softmax(q k^T / sqrt(c)) v`, heads merged.
    ///
    /// # Shapes
    /// `x`: `[n, d]`, `mem`: `[m, d]` -> `[n, d]`.
    pub fn attend(&self, x: &Tensor, mem: &Tensor, diff: bool) -> Result<Tensor> {
        let (q, k, v) = self.heads(x, mem)?;
        let c = x.dim(1)? / self.heads;
        let a = attention_weights(&q, &k, None, 1.0 / (c as f64).sqrt(), diff)?; // [H, n, m]
        merge_heads(&a.matmul(&v)?)
    }
}

/// Feed-forward block: `LN(x + squeeze(ReLU(expand(x))))`, `expand: d -> 2d`.
#[derive(Clone, Debug)]
pub struct Ffn {
    expand: Linear,
    squeeze: Linear,
    norm: Option<Norm>,
}

impl Ffn {
    /// GeoTransformer's `AttentionOutput` (`expand`, `squeeze`, `norm`).
    pub fn new(vb: VarBuilder, d: usize, eps: f64) -> Result<Self> {
        let mut f = Self::mlp(vb.clone(), d)?;
        f.norm = Some(Norm::new(vb.pp("norm"), d, eps)?);
        Ok(f)
    }

    /// The bare MLP `squeeze(ReLU(expand(x)))` (no residual, no norm).
    pub fn mlp(vb: VarBuilder, d: usize) -> Result<Self> {
        Ok(Self {
            expand: torch_linear(d, 2 * d, vb.pp("expand"))?,
            squeeze: torch_linear(2 * d, d, vb.pp("squeeze"))?,
            norm: None,
        })
    }

    /// # Shapes
    /// `x`: `[n, d]` -> `[n, d]`.
    pub fn forward(&self, x: &Tensor, diff: bool) -> Result<Tensor> {
        let h = self.squeeze.forward(&self.expand.forward(x)?.relu()?)?;
        match &self.norm {
            Some(norm) => norm.forward(&(x + h)?, diff),
            None => Ok(h),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};

    #[test]
    fn norm_paths_agree_and_normalise() {
        let dev = Device::Cpu;
        let vm = candle_nn::VarMap::new();
        let n = Norm::new(VarBuilder::from_varmap(&vm, DType::F32, &dev), 4, 1e-5).unwrap();
        let x = Tensor::new(&[[1.0f32, 2.0, 3.0, 4.0], [0.0, 0.0, 0.0, 8.0]], &dev).unwrap();
        let a = n.forward(&x, false).unwrap().to_vec2::<f32>().unwrap();
        let b = n.forward(&x, true).unwrap().to_vec2::<f32>().unwrap();
        // Row 0: mean 2.5, var 1.25 -> (x - 2.5) / sqrt(1.25).
        assert!((a[0][0] + 1.5 / 1.25f32.sqrt()).abs() < 1e-4);
        for (ra, rb) in a.iter().zip(&b) {
            for (x, y) in ra.iter().zip(rb) {
                assert!((x - y).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn attention_with_known_inputs() {
        // One head, identity projections, zero biases: queries that match one key
        // strongly attend to that key's value.
        let dev = Device::Cpu;
        let vm = candle_nn::VarMap::new();
        let p = QkvProj::new(VarBuilder::from_varmap(&vm, DType::F32, &dev), 2, 1).unwrap();
        for (name, var) in vm.data().lock().unwrap().iter() {
            let t = if name.ends_with("weight") {
                Tensor::eye(2, DType::F32, &dev)
            } else {
                Tensor::zeros(2, DType::F32, &dev)
            };
            var.set(&t.unwrap()).unwrap();
        }
        let x = Tensor::new(&[[10.0f32, 0.0]], &dev).unwrap();
        let mem = Tensor::new(&[[1.0f32, 0.0], [0.0, 1.0]], &dev).unwrap();
        let out = p.attend(&x, &mem, false).unwrap().to_vec2::<f32>().unwrap();
        // scores (10, 0) / sqrt(2): weights softmax -> w0 = 1 / (1 + e^{-10/sqrt 2}).
        let w0 = 1.0 / (1.0 + (-10.0f32 / 2f32.sqrt()).exp());
        assert!((out[0][0] - w0).abs() < 1e-5 && (out[0][1] - (1.0 - w0)).abs() < 1e-5);
        let d = p.attend(&x, &mem, true).unwrap().to_vec2::<f32>().unwrap();
        assert!((d[0][0] - out[0][0]).abs() < 1e-6);
    }
}
