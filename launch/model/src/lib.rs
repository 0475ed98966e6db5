//! The learned model and the in-process registration: the KPConv-FPN backbone + FEDL
//! transformer + RKDL matcher built from a [`ModelConfig`] with GeoTransformer's key paths
//! (`backbone.*`, `transformer.*`, `optimal_transport.alpha`), the presets, the weights
//! shipped in the binary, and the [`registration::Registrar`] that `register`, `eval`, the
//! trainer's validation and the pipeline's stage processes all call.

mod config;
mod error;
mod exit;
mod fitness;
mod hints;
mod keypoint_metrics;
mod learned;
mod registration;
mod train_forward;
mod weights;

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use d3former_backbone::{frozen_var_builder, is_buffer, KpConvFpn};
use d3former_fedl::Fedl;
use d3former_rkdl::Rkdl;

pub use config::{ModelConfig, Preset, PRESETS};
pub use error::ModelError;
pub use exit::{error_json, exit_code, one_line, report, RegistrationFailed};
pub use fitness::{evaluate_fitness, Fitness, TargetIndex};
pub use keypoint_metrics::{
    mean_curve, repeatability_curves, superpoint_pir, KeypointRadii, KeypointRecord, KR_COUNTS,
};
pub use learned::{FedlOutput, LearnedCloud};
pub use registration::{
    default_preset, load_model, load_weights, subsample, BackboneStage, CloudFeatures, FedlStage,
    Method, PoseEstimator, RegisterOptions, Registrar, Registration, RkdlStage, Scene, Timings,
};
pub use train_forward::{CoarseForward, PreparedCloud, Segmenter};
pub use weights::{expected_shapes, read_checked, read_checked_bytes, write_checksum};

/// The three learned stages of one preset.
#[derive(Clone)]
pub struct Model {
    pub cfg: ModelConfig,
    pub backbone: KpConvFpn,
    pub fedl: Fedl,
    pub rkdl: Rkdl,
    /// The trainable variables when built by [`Model::random`] / [`Model::load`]
    /// (empty after [`Model::new`] with a foreign `VarBuilder`).
    pub varmap: VarMap,
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("cfg", &self.cfg)
            .field("parameters", &self.parameter_count())
            .finish_non_exhaustive()
    }
}

/// Key-path prefixes of the stages (GeoTransformer's); RKDL's one tensor,
/// `optimal_transport.alpha`, sits at the root.
const BACKBONE: &str = "backbone";
const FEDL: &str = "transformer";

impl Model {
    /// Builds the stages from `vb` (the model root).
    pub fn new(vb: VarBuilder, cfg: &ModelConfig) -> Result<Self, ModelError> {
        cfg.validate()?;
        Ok(Self {
            cfg: cfg.clone(),
            backbone: KpConvFpn::new(vb.pp(BACKBONE), &cfg.backbone)?,
            fedl: Fedl::new(vb.pp(FEDL), &cfg.fedl)?,
            rkdl: Rkdl::new(vb.clone(), &cfg.rkdl)?,
            varmap: VarMap::new(),
        })
    }

    /// Random weights, deterministic in `seed` (each tensor drawn from a
    /// ChaCha8 stream seeded by the seed and its name; GeoTransformer's init
    /// kinds: Kaiming for weights, uniform biases, LayerNorm 1 / 0, alpha 1).
    pub fn random(cfg: &ModelConfig, seed: u64) -> Result<Self, ModelError> {
        let varmap = VarMap::new();
        let vb = frozen_var_builder(&varmap, seed, HashMap::new(), DType::F32, &Device::Cpu);
        Ok(Self {
            varmap,
            ..Self::new(vb, cfg)?
        })
    }

    /// Weights from a safetensors file, checked tensor by tensor against `cfg`.
    pub fn load(cfg: &ModelConfig, path: &Path) -> Result<Self, ModelError> {
        ModelWeights::read(cfg, path)?.model()
    }

    /// Every tensor to save: variables plus buffers (KPConv kernel points).
    pub fn tensors(&self) -> HashMap<String, Tensor> {
        d3former_backbone::model_tensors(&self.varmap, &self.backbone.named_buffers())
    }

    /// Writes [`Self::tensors`] as safetensors.
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        candle_core::safetensors::save(&self.tensors(), path).map_err(|e| ModelError::WeightsFile {
            path: path.to_path_buf(),
            msg: e.to_string(),
        })
    }

    /// Trainable parameters by top-level part (`backbone`, `transformer`, ...),
    /// sorted by name; buffers excluded.
    pub fn parameter_breakdown(&self) -> Vec<(String, usize)> {
        let mut parts: std::collections::BTreeMap<String, usize> = Default::default();
        if let Ok(data) = self.varmap.data().lock() {
            for (name, var) in data.iter().filter(|(n, _)| !is_buffer(n)) {
                let top = name.split('.').next().unwrap_or("").to_string();
                *parts.entry(top).or_default() += var.elem_count();
            }
        }
        parts.into_iter().collect()
    }

    /// Trainable parameters, FEDL's saliency layers included.
    pub fn parameter_count(&self) -> usize {
        self.parameter_breakdown().iter().map(|(_, n)| n).sum()
    }

    /// Parameters of FEDL's saliency-guided layers (absent from GeoTransformer).
    pub fn fedl_extra_parameter_count(&self) -> usize {
        self.varmap
            .data()
            .lock()
            .map(|d| {
                d.iter()
                    .filter(|(n, _)| n.contains(".saliency_layers."))
                    .map(|(_, v)| v.elem_count())
                    .sum()
            })
            .unwrap_or(0)
    }
}

/// A model's configuration and its checked tensors, before any stage is built: the whole
/// model for `register` / `eval`, or one stage for the pipeline process that runs it (the
/// `fedl` process holds FEDL's weights only, `rkdl` RKDL's).
pub struct ModelWeights {
    pub cfg: ModelConfig,
    tensors: HashMap<String, Tensor>,
}

impl ModelWeights {
    /// A safetensors file, checked tensor by tensor against `cfg` (and against the sha256
    /// beside it, where there is one).
    pub fn read(cfg: &ModelConfig, path: &Path) -> Result<Self, ModelError> {
        Ok(Self {
            cfg: cfg.clone(),
            tensors: read_checked(cfg, path)?,
        })
    }

    /// Safetensors bytes (see [`ModelWeights::read`]); `name` names them in errors.
    pub fn from_bytes(cfg: &ModelConfig, name: &Path, bytes: &[u8]) -> Result<Self, ModelError> {
        Ok(Self {
            cfg: cfg.clone(),
            tensors: weights::read_checked_bytes(cfg, name, bytes)?,
        })
    }

    /// The validated config and every checked tensor (to build a trainable model from).
    pub fn into_parts(self) -> (ModelConfig, HashMap<String, Tensor>) {
        (self.cfg, self.tensors)
    }

    /// The tensors whose key path `keep` accepts, as a frozen var builder at the root.
    fn var_builder(self, keep: impl Fn(&str) -> bool) -> (VarMap, VarBuilder<'static>) {
        let tensors = self.tensors.into_iter().filter(|(k, _)| keep(k)).collect();
        let varmap = VarMap::new();
        let vb = frozen_var_builder(&varmap, 0, tensors, DType::F32, &Device::Cpu);
        (varmap, vb)
    }

    /// The whole model.
    pub fn model(self) -> Result<Model, ModelError> {
        let cfg = self.cfg.clone();
        let (varmap, vb) = self.var_builder(|_| true);
        Ok(Model {
            varmap,
            ..Model::new(vb, &cfg)?
        })
    }

    /// The validated config and a var builder at `prefix` over that stage's tensors only.
    fn stage(self, prefix: &str) -> Result<(ModelConfig, VarBuilder<'static>), ModelError> {
        let cfg = self.cfg.clone();
        cfg.validate()?;
        let dotted = format!("{prefix}.");
        let (_, vb) = self.var_builder(|k| k.starts_with(&dotted));
        Ok((cfg, vb.pp(prefix)))
    }

    /// The backbone alone, from the `backbone.*` tensors only.
    pub fn backbone(self) -> Result<KpConvFpn, ModelError> {
        let (cfg, vb) = self.stage(BACKBONE)?;
        Ok(KpConvFpn::new(vb, &cfg.backbone)?)
    }

    /// FEDL alone, from the `transformer.*` tensors only.
    pub fn fedl(self) -> Result<Fedl, ModelError> {
        let (cfg, vb) = self.stage(FEDL)?;
        Ok(Fedl::new(vb, &cfg.fedl)?)
    }

    /// RKDL alone, from the tensors that are neither the backbone's nor FEDL's.
    pub fn rkdl(self) -> Result<Rkdl, ModelError> {
        let cfg = self.cfg.clone();
        cfg.validate()?;
        let (b, f) = (format!("{BACKBONE}."), format!("{FEDL}."));
        let (_, vb) = self.var_builder(|k| !k.starts_with(&b) && !k.starts_with(&f));
        Ok(Rkdl::new(vb, &cfg.rkdl)?)
    }
}

/// The weights shipped inside the binary (`models/<preset>/model.safetensors`,
/// trained by `d3former train`), by preset name.
pub fn embedded(preset: &str) -> anyhow::Result<Model> {
    Ok(embedded_weights(preset)?.model()?)
}

/// [`embedded`]'s checked tensors, before any stage is built.
pub fn embedded_weights(preset: &str) -> anyhow::Result<ModelWeights> {
    let cfg = ModelConfig::preset(preset)?;
    // The bytes and the sha256 their MODEL_CARD records (build.rs reads it from the card).
    let Some((bytes, sha256)) = Preset::named(preset).and_then(Preset::embedded_weights) else {
        anyhow::bail!("this build embeds no model for preset {preset}");
    };
    let name = Path::new("<embedded>")
        .join(preset)
        .join("model.safetensors");
    let card = format!("models/{preset}/MODEL_CARD.md");
    weights::verify_checksum(&name, bytes, sha256, &card)?;
    Ok(ModelWeights::from_bytes(&cfg, &name, bytes)?)
}

#[cfg(test)]
mod tests;
