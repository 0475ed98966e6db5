//! Unary (Linear + GroupNorm [+ LeakyReLU]), last unary (Linear) and KPConv blocks.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;
use d3former_common::nn::Linear;

use crate::group_norm::GroupNorm;
use crate::kpconv::{KpConv, KpConvPath, Neighborhood};

/// candle-nn's `linear` (its initialisation and keys) as the common crate's [`Linear`],
/// whose bias has its own backward.
fn linear(in_dim: usize, out_dim: usize, vb: VarBuilder) -> Result<Linear> {
    Ok(candle_nn::linear(in_dim, out_dim, vb)?.into())
}

/// Weights: `<prefix>.mlp.{weight [out, in], bias [out]}`, `<prefix>.norm.norm.{weight, bias}`.
#[derive(Clone, Debug)]
pub struct UnaryBlock {
    mlp: Linear,
    norm: GroupNorm,
    relu: bool,
}

impl UnaryBlock {
    pub fn new(
        vb: VarBuilder,
        in_dim: usize,
        out_dim: usize,
        groups: usize,
        relu: bool,
    ) -> Result<Self> {
        Ok(Self {
            mlp: linear(in_dim, out_dim, vb.pp("mlp"))?,
            norm: GroupNorm::new(vb.pp("norm"), groups, out_dim)?,
            relu,
        })
    }

    /// # Shapes
    /// `[n, in]` -> `[n, out]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let x = self.mlp.forward(x)?;
        if self.relu {
            self.norm.forward_leaky(&x)
        } else {
            self.norm.forward(&x)
        }
    }
}

/// Weights: `<prefix>.mlp.{weight [out, in], bias [out]}` (no norm, no activation).
#[derive(Clone, Debug)]
pub struct LastUnaryBlock {
    mlp: Linear,
}

impl LastUnaryBlock {
    pub fn new(vb: VarBuilder, in_dim: usize, out_dim: usize) -> Result<Self> {
        Ok(Self {
            mlp: linear(in_dim, out_dim, vb.pp("mlp"))?,
        })
    }

    /// # Shapes
    /// `[n, in]` -> `[n, out]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.mlp.forward(x)
    }
}

/// KPConv -> GroupNorm -> LeakyReLU. Weights: `<prefix>.KPConv.*`, `<prefix>.norm.norm.*`.
#[derive(Clone, Debug)]
pub struct ConvBlock {
    pub(crate) kpconv: KpConv,
    norm: GroupNorm,
}

/// Geometry of one KPConv layer: kernel size, radius and sigma in metres, GN groups.
#[derive(Clone, Copy, Debug)]
pub struct ConvGeometry {
    pub kernel_size: usize,
    pub radius_m: f64,
    pub sigma_m: f64,
    pub groups: usize,
}

impl ConvBlock {
    pub fn new(vb: VarBuilder, in_dim: usize, out_dim: usize, g: ConvGeometry) -> Result<Self> {
        Ok(Self {
            kpconv: KpConv::new(
                vb.pp("KPConv"),
                in_dim,
                out_dim,
                g.kernel_size,
                g.radius_m,
                g.sigma_m,
                true,
            )?,
            norm: GroupNorm::new(vb.pp("norm"), g.groups, out_dim)?,
        })
    }

    /// # Shapes
    /// `feats: [n, in]` -> `[m, out]` (`m` queries of `neighbors`).
    pub fn forward(&self, feats: &Tensor, at: Neighborhood, path: KpConvPath) -> Result<Tensor> {
        let x = self.kpconv.forward(feats, at, path)?;
        self.norm.forward_leaky(&x)
    }
}
