//! FEDL's saliency-guided intra attention (docs/method.md §8): queries from the
//! non-salient superpoints of a cloud, keys and values from its salient ones;
//! `F_NS <- LN(F_NS + MLP(A_NS))`, salient features unchanged.
//! Key paths: `attention.{proj_q,proj_k,proj_v}`, `mlp.{expand,squeeze}`, `norm`.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

use d3former_common::profile;

use crate::attention::{Ffn, Norm, QkvProj};
use crate::flops;

#[derive(Clone, Debug)]
pub struct SalLayer {
    qkv: QkvProj,
    mlp: Ffn,
    norm: Norm,
}

impl SalLayer {
    pub fn new(vb: VarBuilder, d: usize, heads: usize, eps: f64) -> Result<Self> {
        Ok(Self {
            qkv: QkvProj::new(vb.pp("attention"), d, heads)?,
            mlp: Ffn::mlp(vb.pp("mlp"), d)?,
            norm: Norm::new(vb.pp("norm"), d, eps)?,
        })
    }

    /// With no salient or no non-salient superpoint the layer is the identity.
    ///
    /// # Shapes
    /// `x`: `[n, d]`, `salient`: `[n]` -> `[n, d]`.
    pub fn forward(&self, x: &Tensor, salient: &[bool], diff: bool) -> Result<Tensor> {
        let n = x.dim(0)?;
        if salient.len() != n {
            candle_core::bail!(
                "saliency mask has {} entries for {} superpoints",
                salient.len(),
                n
            );
        }
        let s_idx: Vec<u32> = (0..n as u32).filter(|&i| salient[i as usize]).collect();
        let ns_idx: Vec<u32> = (0..n as u32).filter(|&i| !salient[i as usize]).collect();
        if s_idx.is_empty() || ns_idx.is_empty() {
            return Ok(x.clone());
        }
        let _span = profile::span("fedl.sal")
            .flops(|| flops::sal_layer(ns_idx.len(), s_idx.len(), x.dims2().map_or(0, |d| d.1)));
        let dev = x.device();
        let f_s = x.index_select(&Tensor::new(s_idx.as_slice(), dev)?, 0)?; // [n_s, d]
        let f_ns = x.index_select(&Tensor::new(ns_idx.as_slice(), dev)?, 0)?; // [n_ns, d]
        let a_ns = self.qkv.attend(&f_ns, &f_s, diff)?; // [n_ns, d]
        let f_ns = self
            .norm
            .forward(&(f_ns + self.mlp.forward(&a_ns, diff)?)?, diff)?;
        // Put the updated rows back: out = cat[x, f_ns][perm], differentiable.
        let mut perm: Vec<u32> = (0..n as u32).collect();
        for (pos, &i) in ns_idx.iter().enumerate() {
            perm[i as usize] = (n + pos) as u32;
        }
        Tensor::cat(&[x, &f_ns], 0)?.index_select(&Tensor::new(perm.as_slice(), dev)?, 0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};

    #[test]
    fn salient_rows_unchanged_nonsalient_see_only_salient() {
        let dev = Device::Cpu;
        let vm = candle_nn::VarMap::new();
        let layer =
            SalLayer::new(VarBuilder::from_varmap(&vm, DType::F32, &dev), 8, 2, 1e-5).unwrap();
        let x = Tensor::randn(0f32, 1.0, (5, 8), &dev).unwrap();
        let mask = [true, false, true, false, false];
        let y = layer.forward(&x, &mask, false).unwrap();
        let (xv, yv) = (x.to_vec2::<f32>().unwrap(), y.to_vec2::<f32>().unwrap());
        assert_eq!(xv[0], yv[0]);
        assert_eq!(xv[2], yv[2]);
        assert_ne!(xv[1], yv[1]);
        // Changing another non-salient row must not change row 1 (it only queries S).
        let mut x2 = xv.clone();
        x2[3] = vec![5.0; 8];
        let y2 = layer
            .forward(&Tensor::new(x2, &dev).unwrap(), &mask, true)
            .unwrap()
            .to_vec2::<f32>()
            .unwrap();
        for (a, b) in yv[1].iter().zip(&y2[1]) {
            assert!((a - b).abs() < 1e-5);
        }
        // All salient: identity.
        let z = layer
            .forward(&x, &[true; 5], false)
            .unwrap()
            .to_vec2::<f32>()
            .unwrap();
        assert_eq!(z, xv);
    }
}
