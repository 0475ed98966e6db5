//! KPConv bottleneck residual block (GeoTransformer's `ResidualBlock`).

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

use crate::blocks::{ConvGeometry, UnaryBlock};
use crate::group_norm::GroupNorm;
use crate::kpconv::{KpConv, KpConvPath, Neighborhood};
use crate::ops::{leaky_relu, maxpool};

/// `mid = out / 4`; `unary1` (only when `in != mid`) -> KPConv(mid -> mid) -> GN ->
/// LeakyReLU -> `unary2` (Linear + GN); shortcut = max-pool over the subsampling
/// neighbours if strided, then `unary_shortcut` (Linear + GN) if `in != out`;
/// output LeakyReLU(x + shortcut).
///
/// Weights: `<prefix>.unary1.*`, `<prefix>.KPConv.*`, `<prefix>.norm_conv.norm.*`,
/// `<prefix>.unary2.*`, `<prefix>.unary_shortcut.*`.
#[derive(Clone, Debug)]
pub struct ResidualBlock {
    unary1: Option<UnaryBlock>,
    pub(crate) kpconv: KpConv,
    norm_conv: GroupNorm,
    unary2: UnaryBlock,
    unary_shortcut: Option<UnaryBlock>,
    strided: bool,
}

impl ResidualBlock {
    pub fn new(
        vb: VarBuilder,
        in_dim: usize,
        out_dim: usize,
        g: ConvGeometry,
        strided: bool,
    ) -> Result<Self> {
        let mid = out_dim / 4;
        let unary1 = if in_dim != mid {
            Some(UnaryBlock::new(
                vb.pp("unary1"),
                in_dim,
                mid,
                g.groups,
                true,
            )?)
        } else {
            None
        };
        let unary_shortcut = if in_dim != out_dim {
            Some(UnaryBlock::new(
                vb.pp("unary_shortcut"),
                in_dim,
                out_dim,
                g.groups,
                false,
            )?)
        } else {
            None
        };
        Ok(Self {
            unary1,
            kpconv: KpConv::new(
                vb.pp("KPConv"),
                mid,
                mid,
                g.kernel_size,
                g.radius_m,
                g.sigma_m,
                true,
            )?,
            norm_conv: GroupNorm::new(vb.pp("norm_conv"), g.groups, mid)?,
            unary2: UnaryBlock::new(vb.pp("unary2"), mid, out_dim, g.groups, false)?,
            unary_shortcut,
            strided,
        })
    }

    /// # Shapes
    /// `feats: [n, in]` on `support` -> `[m, out]` on `query`; strided blocks use the
    /// subsampling table (queries = next level), others the same-level table.
    pub fn forward(&self, feats: &Tensor, at: Neighborhood, path: KpConvPath) -> Result<Tensor> {
        let x = match &self.unary1 {
            Some(u) => u.forward(feats)?,
            None => feats.clone(),
        }; // [n, mid]
        let x = self.kpconv.forward(&x, at, path)?; // [m, mid]
        let x = self.norm_conv.forward_leaky(&x)?;
        let x = self.unary2.forward(&x)?; // [m, out]
        let shortcut = if self.strided {
            maxpool(feats, at.neighbors)?
        } else {
            feats.clone()
        }; // [m, in]
        let shortcut = match &self.unary_shortcut {
            Some(u) => u.forward(&shortcut)?,
            None => shortcut,
        };
        leaky_relu(&(x + shortcut)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pyramid_tensors::PyramidTensors;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;
    use d3former_common::geometry::{build_pyramid, PyramidConfig};

    #[test]
    fn strided_and_plain_block_shapes() {
        let pts: Vec<[f32; 3]> = (0..512)
            .map(|i| {
                [
                    (i % 8) as f32 + 0.5,
                    ((i / 8) % 8) as f32 + 0.5,
                    (i / 64) as f32 + 0.5,
                ]
            })
            .collect();
        let cfg = PyramidConfig {
            num_stages: 2,
            init_voxel_size: 1.0,
            init_radius: 1.5,
            init_sigma: 1.0,
            neighbor_limits: vec![27, 27],
        };
        let pyr = PyramidTensors::new(&build_pyramid(&pts, &cfg).unwrap(), &Device::Cpu).unwrap();
        let (n0, n1) = (pyr.levels[0].points.len(), pyr.levels[1].points.len());
        assert_eq!((n0, n1), (512, 64));
        let map = VarMap::new();
        let vb = VarBuilder::from_varmap(&map, DType::F32, &Device::Cpu);
        let g = ConvGeometry {
            kernel_size: 15,
            radius_m: 1.5,
            sigma_m: 1.0,
            groups: 4,
        };
        let x = Tensor::ones((n0, 16), DType::F32, &Device::Cpu).unwrap();
        let plain = ResidualBlock::new(vb.pp("a"), 16, 32, g, false).unwrap();
        let strided = ResidualBlock::new(vb.pp("b"), 16, 16, g, true).unwrap();
        for path in [KpConvPath::Generic, KpConvPath::Fused] {
            let l0 = &pyr.levels[0];
            let y = plain
                .forward(
                    &x,
                    Neighborhood {
                        query: l0,
                        support: l0,
                        neighbors: &l0.neighbors,
                        frames: None,
                    },
                    path,
                )
                .unwrap();
            assert_eq!(y.dims(), &[512, 32]);
            let z = strided
                .forward(
                    &x,
                    Neighborhood {
                        query: &pyr.levels[1],
                        support: l0,
                        neighbors: &pyr.subsampling[0],
                        frames: None,
                    },
                    path,
                )
                .unwrap();
            assert_eq!(z.dims(), &[64, 16]);
        }
        let data = map.data().lock().unwrap();
        // in 16 != mid 8 -> unary1; strided 16 -> 16 has no unary_shortcut; mid 4 = in? no.
        assert!(
            data.contains_key("a.unary1.mlp.weight")
                && data.contains_key("a.unary_shortcut.mlp.weight")
        );
        assert!(
            data.contains_key("b.unary1.mlp.weight")
                && !data.contains_key("b.unary_shortcut.mlp.weight")
        );
        assert_eq!(data["b.KPConv.weights"].dims(), &[15, 4, 4]);
    }
}
