//! The KPConv-FPN encoder-decoder (GeoTransformer's `KPConvFPN`, any stage count).

use std::sync::Arc;

use candle_core::{DType, Result as CResult, Tensor};
use candle_nn::VarBuilder;
use d3former_common::geometry::local_frames;
use d3former_common::profile;

use crate::blocks::{ConvBlock, ConvGeometry, LastUnaryBlock, UnaryBlock};
use crate::config::{BackboneConfig, KernelFrame};
use crate::error::{BackboneError, Result};
use crate::flops::block_flops;
use crate::kpconv::{KpConv, KpConvPath, Neighborhood};
use crate::kpconv_fused::KernelFrames;
use crate::ops::nearest_upsample;
use crate::output::BackboneOutput;
use crate::pyramid_tensors::PyramidTensors;
use crate::residual::ResidualBlock;

#[derive(Clone, Debug)]
enum EncoderBlock {
    Conv(ConvBlock),
    Res(ResidualBlock),
}

impl EncoderBlock {
    fn kpconv(&self) -> &KpConv {
        match self {
            Self::Conv(b) => &b.kpconv,
            Self::Res(b) => &b.kpconv,
        }
    }
}

/// The local frames of every KPConv neighbourhood of a pyramid: `same[l]` for the
/// same-level table of level `l`, `subsampling[l]` for the strided table `l -> l+1`.
/// Computed once per forward, from the points alone (no gradient flows through them).
struct LevelFrames {
    same: Vec<Arc<KernelFrames>>,
    subsampling: Vec<Arc<KernelFrames>>,
}

impl LevelFrames {
    fn new(pyr: &PyramidTensors, cylindrical: bool) -> Self {
        let lv = &pyr.levels;
        let frames = |query, support, table| {
            Arc::new(KernelFrames {
                frames: local_frames(query, support, table),
                cylindrical,
            })
        };
        let same = lv
            .iter()
            .map(|l| frames(&l.points, &l.points, &l.neighbors.table))
            .collect();
        let subsampling = pyr
            .subsampling
            .iter()
            .enumerate()
            .map(|(l, t)| frames(&lv[l + 1].points, &lv[l].points, &t.table))
            .collect();
        Self { same, subsampling }
    }
}

/// KPConv-FPN. Level `l` (1-based stage `l+1`) has blocks `encoder{l+1}_{1,2,3}`
/// (stage 1: ConvBlock `input -> d`, Res `d -> 2d`; later: strided Res at the previous
/// radius, Res doubling the width, Res); decoders `decoder{l+1}` for levels from the
/// coarsest-1 down to `dense_level` (UnaryBlock, the last one a LastUnaryBlock to
/// `output_dim`). Build it with `vb.pp("backbone")` to get GeoTransformer's key paths.
#[derive(Clone, Debug)]
pub struct KpConvFpn {
    cfg: BackboneConfig,
    encoders: Vec<Vec<EncoderBlock>>,
    decoders: Vec<UnaryBlock>,
    last: LastUnaryBlock,
}

impl KpConvFpn {
    pub fn new(vb: VarBuilder, cfg: &BackboneConfig) -> Result<Self> {
        cfg.validate()?;
        let s = cfg.num_stages();
        let geo = |l: usize| ConvGeometry {
            kernel_size: cfg.kernel_size,
            radius_m: cfg.radius_m(l),
            sigma_m: cfg.sigma_m(l),
            groups: cfg.group_norm,
        };
        let mut encoders = Vec::with_capacity(s);
        for l in 0..s {
            let name = |i: usize| format!("encoder{}_{}", l + 1, i);
            let w = cfg.level_dim(l);
            let blocks = if l == 0 {
                vec![
                    EncoderBlock::Conv(ConvBlock::new(
                        vb.pp(name(1)),
                        cfg.input_dim,
                        cfg.init_dim,
                        geo(0),
                    )?),
                    EncoderBlock::Res(ResidualBlock::new(
                        vb.pp(name(2)),
                        cfg.init_dim,
                        w,
                        geo(0),
                        false,
                    )?),
                ]
            } else {
                let prev = cfg.level_dim(l - 1);
                vec![
                    EncoderBlock::Res(ResidualBlock::new(
                        vb.pp(name(1)),
                        prev,
                        prev,
                        geo(l - 1),
                        true,
                    )?),
                    EncoderBlock::Res(ResidualBlock::new(vb.pp(name(2)), prev, w, geo(l), false)?),
                    EncoderBlock::Res(ResidualBlock::new(vb.pp(name(3)), w, w, geo(l), false)?),
                ]
            };
            encoders.push(blocks);
        }
        let mut decoders = Vec::new();
        let mut latent = cfg.level_dim(s - 1);
        for l in (cfg.dense_level + 1..s - 1).rev() {
            let w = cfg.level_dim(l);
            decoders.push(UnaryBlock::new(
                vb.pp(format!("decoder{}", l + 1)),
                latent + w,
                w,
                cfg.group_norm,
                true,
            )?);
            latent = w;
        }
        let dl = cfg.dense_level;
        let last = LastUnaryBlock::new(
            vb.pp(format!("decoder{}", dl + 1)),
            latent + cfg.level_dim(dl),
            cfg.output_dim,
        )?;
        Ok(Self {
            cfg: cfg.clone(),
            encoders,
            decoders,
            last,
        })
    }

    pub fn config(&self) -> &BackboneConfig {
        &self.cfg
    }

    /// The non-trainable `kernel_points` buffers with their full key paths; save them
    /// beside the `VarMap`'s tensors.
    pub fn named_buffers(&self) -> Vec<(String, Tensor)> {
        self.encoders
            .iter()
            .flatten()
            .map(|b| b.kpconv().kernel_points_buffer())
            .collect()
    }

    /// Differentiable forward (generic candle ops): use for training.
    ///
    /// # Shapes
    /// See [`BackboneOutput`].
    pub fn forward(&self, pyr: &PyramidTensors) -> Result<BackboneOutput> {
        self.forward_with(pyr, KpConvPath::Generic)
    }

    /// Forward with the fused KPConv kernel (`KpConvPath::Fused`): equals `forward` to
    /// float rounding, gradients included, and is several times faster; use it for
    /// inference (and for training once the gradient test convinces you).
    pub fn forward_inference(&self, pyr: &PyramidTensors) -> Result<BackboneOutput> {
        self.forward_with(pyr, KpConvPath::Fused)
    }

    pub fn forward_with(&self, pyr: &PyramidTensors, path: KpConvPath) -> Result<BackboneOutput> {
        let s = self.cfg.num_stages();
        if pyr.num_levels() != s {
            return Err(BackboneError::Pyramid(format!(
                "{} levels for a {s}-stage backbone",
                pyr.num_levels()
            )));
        }
        let feats = self.encode(pyr, path)?;
        let _span = profile::span("backbone.decoder").flops(|| block_flops(&self.cfg, pyr).1);
        let dl = self.cfg.dense_level;
        let mut latent = feats[s - 1].clone(); // [n_s, c_s]
        let mut decoders = self.decoders.iter();
        for l in (dl..s - 1).rev() {
            let up = nearest_upsample(&latent, &pyr.upsampling[l])?; // [n_l, c]
            let cat = Tensor::cat(&[&up, &feats[l]], 1)?;
            latent = match (l > dl, decoders.next()) {
                (true, Some(d)) => d.forward(&cat)?,
                (false, _) => self.last.forward(&cat)?,
                (true, None) => return Err(BackboneError::Config("decoder count mismatch".into())),
            };
        }
        let top = &pyr.levels[s - 1];
        Ok(BackboneOutput {
            superpoints: top.points.to_vec(),
            superpoint_feats: feats[s - 1].clone(),
            dense_points: pyr.levels[dl].points.to_vec(),
            dense_feats: latent,
            level_points: pyr.levels.iter().map(|l| l.points.to_vec()).collect(),
            superpoint_neighbors: (*top.neighbors.table).clone(),
            superpoint_level: s - 1,
            dense_level: dl,
        })
    }

    /// Encoder outputs of every level, `[n_l, level_dim(l)]`.
    fn encode(&self, pyr: &PyramidTensors, path: KpConvPath) -> CResult<Vec<Tensor>> {
        let lv = &pyr.levels;
        let frames = match self.cfg.kernel_frame {
            KernelFrame::Global => None,
            KernelFrame::Local => Some(LevelFrames::new(pyr, false)),
            KernelFrame::Cylindrical => Some(LevelFrames::new(pyr, true)),
        };
        let dev = lv[0].points_t.device();
        let mut x = Tensor::ones((lv[0].points.len(), self.cfg.input_dim), DType::F32, dev)?;
        let mut feats = Vec::with_capacity(lv.len());
        for (l, blocks) in self.encoders.iter().enumerate() {
            for (i, block) in blocks.iter().enumerate() {
                let strided = l > 0 && i == 0;
                let at = if strided {
                    Neighborhood {
                        query: &lv[l],
                        support: &lv[l - 1],
                        neighbors: &pyr.subsampling[l - 1],
                        frames: frames.as_ref().map(|f| &f.subsampling[l - 1]),
                    }
                } else {
                    Neighborhood {
                        query: &lv[l],
                        support: &lv[l],
                        neighbors: &lv[l].neighbors,
                        frames: frames.as_ref().map(|f| &f.same[l]),
                    }
                };
                let _span = profile::span_with(|| format!("backbone.encoder{}_{}", l + 1, i + 1))
                    .flops(|| block_flops(&self.cfg, pyr).0[l][i]);
                x = match block {
                    EncoderBlock::Conv(b) => b.forward(&x, at, path)?,
                    EncoderBlock::Res(b) => b.forward(&x, at, path)?,
                };
            }
            feats.push(x.clone());
        }
        Ok(feats)
    }
}
