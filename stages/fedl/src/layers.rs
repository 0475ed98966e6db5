//! GeoTransformer's two layer kinds: geometric self-attention
//! (`RPETransformerLayer`) and vanilla cross attention (`TransformerLayer`).
//! Key paths: `attention.attention.{proj_q,proj_k,proj_v[,proj_p]}`,
//! `attention.linear`, `attention.norm`, `output.{expand,squeeze,norm}`.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;
use d3former_common::nn::Linear;

use crate::attention::{merge_heads, torch_linear, Ffn, Norm, QkvProj};
use crate::attention_op::attention_weights;
use d3former_common::profile;

use crate::embedding::LookupTables;
use crate::flops;
use crate::lookup_op::GeoScores;

/// The geometric structure embedding of one cloud, in the form a mode needs.
#[derive(Clone, Copy, Debug)]
pub enum Position<'a> {
    /// `r` `[n, n, d]` from the direct formula (the reference).
    Direct(&'a Tensor),
    /// Sample tables, fused into the scores by one custom op ([`GeoScores`]): inference,
    /// and training with its backward.
    Lookup(&'a LookupTables),
}

/// What follows the attention in both layer kinds: the output projection
/// `attention.linear`, the residual into `attention.norm`, then the FFN `output`.
#[derive(Clone, Debug)]
struct Tail {
    linear: Linear,
    norm: Norm,
    output: Ffn,
}

impl Tail {
    fn new(vb: &VarBuilder, d: usize, eps: f64) -> Result<Self> {
        let att = vb.pp("attention");
        Ok(Self {
            linear: torch_linear(d, d, att.pp("linear"))?,
            norm: Norm::new(att.pp("norm"), d, eps)?,
            output: Ffn::new(vb.pp("output"), d, eps)?,
        })
    }

    /// # Shapes
    /// `attended`: `[n, d]` (heads merged), `x`: `[n, d]` (the layer's input) -> `[n, d]`.
    fn forward(&self, attended: &Tensor, x: &Tensor, diff: bool) -> Result<Tensor> {
        let h = self.linear.forward(attended)?;
        let x = self.norm.forward(&(h + x)?, diff)?;
        self.output.forward(&x, diff)
    }
}

/// Geometric self-attention + FFN.
#[derive(Clone, Debug)]
pub struct GeoSelfLayer {
    qkv: QkvProj,
    proj_p: Linear,
    tail: Tail,
}

impl GeoSelfLayer {
    pub fn new(vb: VarBuilder, d: usize, heads: usize, eps: f64) -> Result<Self> {
        let att = vb.pp("attention").pp("attention");
        Ok(Self {
            qkv: QkvProj::new(att.clone(), d, heads)?,
            proj_p: torch_linear(d, d, att.pp("proj_p"))?,
            tail: Tail::new(&vb, d, eps)?,
        })
    }

    /// `e_ij = (q_i . k_j + q_i . (W_P r_ij + b_P)) / sqrt(d / H)`, softmax over j.
    ///
    /// The term `q_i . b_P` is the same for every key `j` of a row, and a softmax does not
    /// change when a row is shifted by a constant, so it is left out: the weights are
    /// those of the formula (up to rounding; test
    /// `dropping_the_position_bias_leaves_the_layer_unchanged`), and `b_P` gets no
    /// gradient (its true gradient is zero).
    ///
    /// # Shapes
    /// `x`: `[n, d]` -> `[n, d]`.
    pub fn forward(&self, x: &Tensor, pos: Position<'_>, diff: bool) -> Result<Tensor> {
        let (n, d) = x.dims2()?;
        let heads = self.qkv.heads;
        let c = d / heads;
        // FLOPs are counted for the kernel inference and training run; the direct
        // reference (tests only) is not profiled.
        let _span = profile::span("fedl.self").flops(|| match pos {
            Position::Lookup(lt) => flops::self_layer(n, d, heads, lt.op.geo.k),
            Position::Direct(_) => 0,
        });
        let (q, k, v) = self.qkv.heads(x, x)?; // [H, n, c] each

        // q^h . W_P^h r_ij = ((W_P^h)^T q^h) . r_ij: never builds W_P r ([n, n, d]) per
        // layer. qt = (W_P^h)^T q^h: [H, n, c] x [H, c, d] -> [H, n, d].
        let w = self.proj_p.weight().reshape((heads, c, d))?;
        let s = match pos {
            Position::Direct(r) => {
                let qt = q.matmul(&w)?.permute((1, 2, 0))?.contiguous()?; // [n, d, H]
                r.matmul(&qt)?.permute((2, 0, 1))? // [n, n, H] -> [H, n, n]
            }
            Position::Lookup(lt) => {
                let qt = q.matmul(&w)?.contiguous()?;
                let _span = profile::span("fedl.self.geo_scores")
                    .flops(|| flops::geo_scores(n, d, heads, lt.op.geo.k));
                let op = GeoScores(lt.op.clone());
                match diff {
                    true => qt.apply_op3(&lt.dist, &lt.angle, op)?,
                    false => qt.apply_op3_no_bwd(&lt.dist, &lt.angle, &op)?,
                } // [H, n, n]
            }
        };
        let a = attention_weights(&q, &k, Some(&s), 1.0 / (c as f64).sqrt(), diff)?; // [H, n, n]
        self.tail.forward(&merge_heads(&a.matmul(&v)?)?, x, diff)
    }
}

/// Vanilla multi-head attention of `x` over `mem` + FFN.
#[derive(Clone, Debug)]
pub struct CrossLayer {
    qkv: QkvProj,
    tail: Tail,
}

impl CrossLayer {
    pub fn new(vb: VarBuilder, d: usize, heads: usize, eps: f64) -> Result<Self> {
        Ok(Self {
            qkv: QkvProj::new(vb.pp("attention").pp("attention"), d, heads)?,
            tail: Tail::new(&vb, d, eps)?,
        })
    }

    /// # Shapes
    /// `x`: `[n, d]`, `mem`: `[m, d]` -> `[n, d]`.
    pub fn forward(&self, x: &Tensor, mem: &Tensor, diff: bool) -> Result<Tensor> {
        let (n, d) = x.dims2()?;
        let m = mem.dim(0)?;
        let _span = profile::span("fedl.cross").flops(|| flops::cross_layer(n, m, d));
        self.tail.forward(&self.qkv.attend(x, mem, diff)?, x, diff)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::AngleReduction;
    use crate::embedding::GeoEmbedding;
    use crate::geometry::geo_indices;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    #[test]
    fn tabulated_self_attention_equals_direct() {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
        let (d, heads) = (16, 4);
        let emb = GeoEmbedding::new(vb.pp("embedding"), d, AngleReduction::Max).unwrap();
        let layer = GeoSelfLayer::new(vb.pp("layer"), d, heads, 1e-5).unwrap();
        let pts: Vec<[f32; 3]> = (0..7)
            .map(|i| [i as f32 * 0.1, (i * i) as f32 * 0.03, 0.05])
            .collect();
        let g = geo_indices(&pts, 0.2, 15.0, 3);
        let x = Tensor::randn(0f32, 1.0, (7, d), &dev).unwrap();
        let r = emb.forward_direct(&g, &dev).unwrap();
        let tabs = emb
            .lookup_tables(&g, 12.0, crate::embedding::TableSteps::INFERENCE)
            .unwrap();
        let a = layer.forward(&x, Position::Direct(&r), true).unwrap();
        // Inference: the scores op without its backward.
        let b = layer.forward(&x, Position::Lookup(&tabs), false).unwrap();
        let diff = (a - b).and_then(|d| d.abs()?.max_all()?.to_scalar::<f32>());
        let diff = diff.unwrap();
        assert!(diff < 1e-4, "max diff {diff}");
    }

    /// The layer without `q . b_P` equals GeoTransformer's formula with it, written out
    /// with candle ops (`W_P r_ij + b_P` built in full), for a large bias.
    #[test]
    fn dropping_the_position_bias_leaves_the_layer_unchanged() {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
        let (n, d, heads) = (9, 16, 4);
        let c = d / heads;
        let emb = GeoEmbedding::new(vb.pp("embedding"), d, AngleReduction::Max).unwrap();
        let layer = GeoSelfLayer::new(vb.pp("layer"), d, heads, 1e-5).unwrap();
        let bias = vm
            .data()
            .lock()
            .unwrap()
            .get("layer.attention.attention.proj_p.bias")
            .cloned()
            .unwrap();
        let big = d3former_common::candle_ops::check::values(d, 0.37, 3.0);
        bias.set(&Tensor::from_vec(big, d, &dev).unwrap()).unwrap();
        let pts: Vec<[f32; 3]> = (0..n)
            .map(|i| [i as f32 * 0.1, (i * i) as f32 * 0.03, (i % 3) as f32 * 0.05])
            .collect();
        let g = geo_indices(&pts, 0.2, 15.0, 3);
        let x = Tensor::randn(0f32, 1.0, (n, d), &dev).unwrap();
        let r = emb.forward_direct(&g, &dev).unwrap(); // [n, n, d]
        let ours = layer.forward(&x, Position::Direct(&r), false).unwrap();

        let (q, k, v) = layer.qkv.heads(&x, &x).unwrap();
        let p = layer.proj_p.forward(&r).unwrap(); // W_P r + b_P, [n, n, d]
        let p = p
            .reshape((n, n, heads, c))
            .unwrap()
            .permute((2, 0, 1, 3))
            .unwrap();
        let s_p = p
            .broadcast_mul(&q.unsqueeze(2).unwrap())
            .unwrap()
            .sum(3)
            .unwrap();
        let e = (q.matmul(&k.t().unwrap()).unwrap() + s_p).unwrap();
        let scale = 1.0 / (c as f64).sqrt();
        let a = candle_nn::ops::softmax(&(e * scale).unwrap(), candle_core::D::Minus1).unwrap();
        let att = merge_heads(&a.matmul(&v).unwrap()).unwrap();
        let theirs = layer.tail.forward(&att, &x, false).unwrap();
        let diff = d3former_common::candle_ops::check::max_abs_diff(&ours, &theirs);
        assert!(diff < 1e-4, "max diff {diff}");
    }
}
