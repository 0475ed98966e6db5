//! The FEDL transformer (`transformer.*`): in_proj, the block sequence
//! (geometric self-attention, saliency-guided intra attention, cross attention),
//! out_proj and L2 normalisation (docs/method.md §8).
//!
//! Key paths mirror GeoTransformer's `GeometricTransformer`: `in_proj`,
//! `embedding.{proj_d,proj_a}`, `transformer.layers.{i}` (the self / cross layers
//! numbered in order, as in GeoTransformer), `out_proj`; FEDL's layers live under
//! `transformer.saliency_layers.{j}`.

use candle_core::{Device, Tensor};
use candle_nn::VarBuilder;
use d3former_common::nn::Linear;
use d3former_common::profile;

use crate::attention::torch_linear;
use crate::config::{BlockKind, EmbeddingMode, FedlConfig};
use crate::embedding::{GeoEmbedding, LookupTables, TableSteps};
use crate::flops;
use crate::geometry::geo_indices_shared;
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
                    blocks.push(Block::SelfAttn(GeoSelfLayer::new(
                        layers.pp(li),
                        d,
                        h,
                        eps,
                    )?));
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
            in_proj: torch_linear(cfg.input_dim, d, vb.pp("in_proj"))?,
            blocks,
            out_proj: torch_linear(d, cfg.output_dim, vb.pp("out_proj"))?,
        })
    }

    pub fn config(&self) -> &FedlConfig {
        &self.cfg
    }

    /// Inference: the transformer with the tabulated embedding ([`EmbeddingMode::Tabulated`];
    /// how to evaluate the embedding is the caller's choice, [`Self::forward_mode`], not a
    /// model setting).
    ///
    /// # Shapes
    /// `src.feats`: `[n_s, input_dim]`, `tgt.feats`: `[n_t, input_dim]` ->
    /// `(src [n_s, output_dim], tgt [n_t, output_dim])`, rows L2-normalised.
    pub fn forward(
        &self,
        src: FedlInput<'_>,
        tgt: FedlInput<'_>,
    ) -> Result<(Tensor, Tensor), FedlError> {
        self.forward_mode(src, tgt, EmbeddingMode::Tabulated)
    }

    /// [`Self::forward`] with an explicit mode (`Direct` is differentiable).
    pub fn forward_mode(
        &self,
        src: FedlInput<'_>,
        tgt: FedlInput<'_>,
        mode: EmbeddingMode,
    ) -> Result<(Tensor, Tensor), FedlError> {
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
                return Err(FedlError::Input {
                    cloud,
                    reason: "no superpoints".into(),
                });
            }
        }
        let cfg = &self.cfg;
        let diff = mode != EmbeddingMode::Tabulated;
        let dev = src.feats.device().clone();
        let geometry = profile::span("fedl.geometry");
        let g_s = geo_indices_shared(src.points, cfg.sigma_d, cfg.sigma_a_deg, cfg.angle_k);
        let g_t = geo_indices_shared(tgt.points, cfg.sigma_d, cfg.sigma_a_deg, cfg.angle_k);
        drop(geometry);
        let angle_max = 180.0 / cfg.sigma_a_deg;
        let direct = |g| -> Result<Option<Tensor>, FedlError> {
            Ok(match mode {
                EmbeddingMode::Direct => Some(self.embedding.forward_direct(g, &dev)?),
                _ => None,
            })
        };
        let (r_s, r_t) = (direct(&g_s)?, direct(&g_t)?);
        // Inference and training evaluate the embedding with the same tables and kernel
        // (`GeoScores`); training samples no finer than 1/256 and keeps the graph.
        let steps = match mode {
            EmbeddingMode::Lookup => TableSteps::TRAINING,
            _ => TableSteps::INFERENCE,
        };
        let steps = TableSteps {
            tolerance: cfg.table_tolerance,
            ..steps
        };
        // One pair of tables serves both clouds (distance range = the larger one).
        let tables = profile::span("fedl.tables");
        let (l_s, l_t) = match mode {
            EmbeddingMode::Direct => (None, None),
            _ => {
                let mut t = self
                    .embedding
                    .shared_lookup_tables(&[g_s.clone(), g_t.clone()], angle_max, steps)?
                    .into_iter();
                (t.next(), t.next())
            }
        };
        drop(tables);
        let (pos_s, pos_t) = (position(&r_s, &l_s)?, position(&r_t, &l_t)?);
        let (n_s, n_t) = (src.points.len(), tgt.points.len());
        let (c_in, d, c_out) = (cfg.input_dim, cfg.hidden_dim, cfg.output_dim);
        let in_proj = profile::span("fedl.in_proj").flops(|| flops::linear(n_s + n_t, c_in, d));
        let mut f_s = self.in_proj.forward(src.feats)?; // [n_s, d]
        let mut f_t = self.in_proj.forward(tgt.feats)?; // [n_t, d]
        drop(in_proj);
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
        let _span = profile::span("fedl.out_proj").flops(|| flops::linear(n_s + n_t, d, c_out));
        Ok((
            l2_normalize(&self.out_proj.forward(&f_s)?)?,
            l2_normalize(&self.out_proj.forward(&f_t)?)?,
        ))
    }

    /// The compute device of the weights.
    pub fn device(&self) -> Device {
        self.in_proj.weight().device().clone()
    }
}

/// The embedding in the form the mode built.
fn position<'a>(
    r: &'a Option<Tensor>,
    l: &'a Option<LookupTables>,
) -> Result<Position<'a>, FedlError> {
    match (r, l) {
        (Some(r), _) => Ok(Position::Direct(r)),
        (None, Some(l)) => Ok(Position::Lookup(l)),
        (None, None) => Err(FedlError::Config {
            reason: "no geometric embedding was built".into(),
        }),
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

#[cfg(test)]
mod timing {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::{VarBuilder, VarMap};

    /// `cargo test --release -p d3former-fedl timing -- --ignored --nocapture`:
    /// forward / backward wall time of the training path at a given size.
    #[test]
    #[ignore]
    fn training_step_timing() {
        let n: usize = std::env::var("FEDL_N")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(600);
        let cfg = FedlConfig {
            input_dim: 256,
            hidden_dim: 128,
            output_dim: 128,
            ..FedlConfig::default()
        };
        let vm = VarMap::new();
        let fedl = Fedl::new(VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu), &cfg).unwrap();
        let pts: Vec<[f32; 3]> = (0..n)
            .map(|i| {
                let t = i as f32;
                [
                    (t * 0.37).sin() * 2.0,
                    (t * 0.11).cos() * 2.0,
                    (t * 0.07).sin(),
                ]
            })
            .collect();
        let feats = Tensor::randn(0f32, 1.0, (n, 256), &Device::Cpu).unwrap();
        let sal = vec![false; n];
        {
            let mode = EmbeddingMode::Lookup;
            let t = std::time::Instant::now();
            let inp = FedlInput {
                points: &pts,
                feats: &feats,
                salient: &sal,
            };
            let ((a, b), fwd_spans) = d3former_common::profile::record(|| {
                fedl.forward_mode(
                    inp,
                    FedlInput {
                        points: &pts,
                        feats: &feats,
                        salient: &sal,
                    },
                    mode,
                )
                .unwrap()
            });
            for t in d3former_common::profile::totals(&fwd_spans) {
                eprintln!("  {} x{}: {:.0} ms", t.name, t.calls, t.seconds * 1e3);
            }
            let loss = (a.sum_all().unwrap() + b.sqr().unwrap().sum_all().unwrap()).unwrap();
            let fwd = t.elapsed().as_secs_f64();
            let t = std::time::Instant::now();
            let (_g, spans) = d3former_common::profile::record(|| loss.backward().unwrap());
            for t in d3former_common::profile::totals(&spans) {
                eprintln!("  {} x{}: {:.0} ms", t.name, t.calls, t.seconds * 1e3);
            }
            let kernel: f64 = spans
                .iter()
                .filter(|s| s.name == "backward.geo_scores")
                .map(|s| s.seconds)
                .sum();
            eprintln!(
                "n {n} {mode:?}: forward {:.0} ms, backward {:.0} ms (position scores {:.0} ms)",
                fwd * 1e3,
                t.elapsed().as_secs_f64() * 1e3,
                kernel * 1e3
            );
        }
    }
}
