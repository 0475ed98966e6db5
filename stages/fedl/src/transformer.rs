//! The FEDL transformer (`transformer.*`): in_proj, the block sequence
//! (geometric self-attention, saliency-guided intra attention, cross attention),
//! out_proj and L2 normalisation (DESIGN.md §8).
//!
//! Key paths mirror GeoTransformer's `GeometricTransformer`: `in_proj`,
//! `embedding.{proj_d,proj_a}`, `transformer.layers.{i}` (the self / cross layers
//! numbered in order, as in GeoTransformer), `out_proj`; FEDL's layers live under
//! `transformer.saliency_layers.{j}`.

use candle_core::{Device, Module, Tensor};
use candle_nn::{linear, Linear, VarBuilder};

use crate::config::{BlockKind, EmbeddingMode, FedlConfig};
use crate::embedding::{GeoEmbedding, GeoTables};
use crate::geometry::{geo_indices, GeoIndices};
use crate::layers::{CrossLayer, GeoSelfLayer, Position};
use crate::sal::SalLayer;
use crate::FedlError;

/// One cloud's input to [`Fedl::forward`].
#[derive(Clone, Copy, Debug)]
pub struct FedlInput<'a> {
    /// `[n, 3]` superpoint coordinates.
    pub points: &'a [[f32; 3]],
    /// `[n, input_dim]` backbone superpoint features.
    pub feats: &'a Tensor,
    /// `[n]` saliency segmentation (true = salient), see [`crate::salient_masks`].
    pub salient: &'a [bool],
}

#[derive(Clone, Debug)]
enum Block {
    SelfAttn(GeoSelfLayer),
    Sal(SalLayer),
    Cross(CrossLayer),
}

/// The FEDL transformer.
#[derive(Clone, Debug)]
pub struct Fedl {
    cfg: FedlConfig,
    embedding: GeoEmbedding,
    in_proj: Linear,
    blocks: Vec<Block>,
    out_proj: Linear,
}

impl Fedl {
    /// Builds the layers under `vb` (the model passes `vb.pp("transformer")`).
    /// `sal` blocks are not created when `cfg.fedl_attention` is false.
    pub fn new(vb: VarBuilder, cfg: &FedlConfig) -> Result<Self, FedlError> {
        cfg.validate()?;
        let (d, h, eps) = (cfg.hidden_dim, cfg.num_heads, cfg.layer_norm_eps);
        let layers = vb.pp("transformer").pp("layers");
        let sal_layers = vb.pp("transformer").pp("saliency_layers");
        let (mut li, mut si) = (0usize, 0usize);
        let mut blocks = Vec::new();
        for kind in &cfg.blocks {
            match kind {
                BlockKind::SelfAttn => {
                    blocks.push(Block::SelfAttn(GeoSelfLayer::new(layers.pp(li), d, h, eps)?));
                    li += 1;
                }
                BlockKind::Cross => {
                    blocks.push(Block::Cross(CrossLayer::new(layers.pp(li), d, h, eps)?));
                    li += 1;
                }
                BlockKind::Sal if cfg.fedl_attention => {
                    blocks.push(Block::Sal(SalLayer::new(sal_layers.pp(si), d, h, eps)?));
                    si += 1;
                }
                BlockKind::Sal => {}
            }
        }
        Ok(Self {
            cfg: cfg.clone(),
            embedding: GeoEmbedding::new(vb.pp("embedding"), d, cfg.reduction_a)?,
            in_proj: linear(cfg.input_dim, d, vb.pp("in_proj"))?,
            blocks,
            out_proj: linear(d, cfg.output_dim, vb.pp("out_proj"))?,
        })
    }

    pub fn config(&self) -> &FedlConfig {
        &self.cfg
    }

    /// Runs the transformer with the configured [`EmbeddingMode`].
    ///
    /// # Shapes
    /// `src.feats`: `[n_s, input_dim]`, `tgt.feats`: `[n_t, input_dim]` ->
    /// `(src [n_s, output_dim], tgt [n_t, output_dim])`, rows L2-normalised.
    pub fn forward(&self, src: FedlInput<'_>, tgt: FedlInput<'_>) -> Result<(Tensor, Tensor), FedlError> {
        self.forward_mode(src, tgt, self.cfg.embedding_mode)
    }

    /// [`Self::forward`] with an explicit mode (`Direct` is differentiable).
    pub fn forward_mode(&self, src: FedlInput<'_>, tgt: FedlInput<'_>, mode: EmbeddingMode) -> Result<(Tensor, Tensor), FedlError> {
        for (cloud, inp) in [("source", &src), ("target", &tgt)] {
            let (n, c) = inp.feats.dims2()?;
            if n != inp.points.len() || c != self.cfg.input_dim || inp.salient.len() != n {
                return Err(FedlError::Input {
                    cloud,
                    reason: format!(
                        "{} points, feats {:?} (want [{}, {}]), {} saliency flags",
                        inp.points.len(),
                        inp.feats.dims(),
                        inp.points.len(),
                        self.cfg.input_dim,
                        inp.salient.len()
                    ),
                });
            }
            if n == 0 {
                return Err(FedlError::Input { cloud, reason: "no superpoints".into() });
            }
        }
        let cfg = &self.cfg;
        let diff = mode != EmbeddingMode::Tabulated;
        let dev = src.feats.device().clone();
        let g_s = geo_indices(src.points, cfg.sigma_d, cfg.sigma_a_deg, cfg.angle_k);
        let g_t = geo_indices(tgt.points, cfg.sigma_d, cfg.sigma_a_deg, cfg.angle_k);
        let angle_max = 180.0 / cfg.sigma_a_deg;
        let direct = |g| -> Result<Option<Tensor>, FedlError> {
            Ok(match mode {
                EmbeddingMode::Direct => Some(self.embedding.forward_direct(g, &dev)?),
                EmbeddingMode::Lookup => Some(self.embedding.forward_lookup(g, angle_max, cfg.table_tolerance, 0.05)?),
                EmbeddingMode::Tabulated => None,
            })
        };
        let (r_s, r_t) = (direct(&g_s)?, direct(&g_t)?);
        // One pair of tables serves both clouds (distance range = the larger one).
        let tabs = if diff {
            None
        } else {
            Some(self.embedding.tables(g_s.rho_max().max(g_t.rho_max()), angle_max, cfg.table_tolerance, 0.05)?)
        };
        let (pos_s, pos_t) = (position(&r_s, &g_s, &tabs)?, position(&r_t, &g_t, &tabs)?);
        let mut f_s = self.in_proj.forward(src.feats)?; // [n_s, d]
        let mut f_t = self.in_proj.forward(tgt.feats)?; // [n_t, d]
        for block in &self.blocks {
            match block {
                Block::SelfAttn(l) => {
                    f_t = l.forward(&f_t, pos_t, diff)?;
                    f_s = l.forward(&f_s, pos_s, diff)?;
                }
                Block::Sal(l) => {
                    f_t = l.forward(&f_t, tgt.salient, diff)?;
                    f_s = l.forward(&f_s, src.salient, diff)?;
                }
                Block::Cross(l) => {
                    f_t = l.forward(&f_t, &f_s, diff)?;
                    f_s = l.forward(&f_s, &f_t, diff)?;
                }
            }
        }
        Ok((l2_normalize(&self.out_proj.forward(&f_s)?)?, l2_normalize(&self.out_proj.forward(&f_t)?)?))
    }

    /// The compute device of the weights.
    pub fn device(&self) -> Device {
        self.in_proj.weight().device().clone()
    }
}

/// The embedding in the form the mode built.
fn position<'a>(r: &'a Option<Tensor>, g: &'a GeoIndices, tab: &'a Option<GeoTables>) -> Result<Position<'a>, FedlError> {
    match (r, tab) {
        (Some(r), _) => Ok(Position::Direct(r)),
        (None, Some(t)) => Ok(Position::Tabulated(g, t)),
        (None, None) => Err(FedlError::Config { reason: "no geometric embedding was built".into() }),
    }
}

/// Row-wise `x / max(|x|, 1e-12)` (PyTorch's `F.normalize`).
///
/// # Shapes
/// `[n, c]` -> `[n, c]`.
pub fn l2_normalize(x: &Tensor) -> candle_core::Result<Tensor> {
    let norm = x.sqr()?.sum_keepdim(1)?.sqrt()?.clamp(1e-12f32, f32::MAX)?;
    x.broadcast_div(&norm)
}
