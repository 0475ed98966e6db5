//! d3former backbone stage: GeoTransformer's KPConv-FPN in candle (docs/method.md §4-5).
//!
//! One cloud's pyramid in ([`PyramidTensors`]), superpoint and dense features out
//! ([`BackboneOutput`]). Key paths mirror GeoTransformer's PyTorch `state_dict` when the
//! model is built with `vb.pp("backbone")` (`backbone.encoder1_1.KPConv.weights`, ...).
//!
//! ```no_run
//! # use d3former_backbone::*;
//! # fn demo(pyramid: &d3former_common::geometry::Pyramid, toml_text: &str) -> Result<()> {
//! // toml_text: the text of configs/indoor-small.toml
//! let cfg = BackboneConfig::from_model_toml(toml_text, "configs/indoor-small.toml")?;
//! let varmap = candle_nn::VarMap::new();
//! let vb = seeded_var_builder(&varmap, 42, Default::default(), candle_core::DType::F32, &candle_core::Device::Cpu);
//! let model = KpConvFpn::new(vb.pp("backbone"), &cfg)?;
//! let input = PyramidTensors::new(pyramid, &candle_core::Device::Cpu)?;
//! let out = model.forward_inference(&input)?;
//! # Ok(()) }
//! ```

mod backbone;
mod blocks;
mod checkpoint;
mod config;
mod error;
mod flops;
mod group_norm;
mod group_norm_op;
mod init;
mod kernel_points;
mod kpconv;
mod kpconv_fused;
mod ops;
mod output;
mod pyramid_tensors;
mod residual;
mod torch_zip;
mod weights_io;

pub use backbone::KpConvFpn;
pub use checkpoint::{map_state_dict, read_torch_checkpoint, to_f32, ImportReport};
pub use config::{BackboneConfig, KernelFrame};
pub use error::{BackboneError, Result};
pub use flops::{backbone_flops, block_flops, kpconv_flops};
pub use group_norm::GroupNorm;
pub use init::{frozen_var_builder, is_buffer, parameter_count, seeded_var_builder};
pub use kpconv::KpConvPath;
pub use ops::leaky_relu;
pub use output::BackboneOutput;
pub use pyramid_tensors::PyramidTensors;
pub use torch_zip::write_torch_zip;
pub use weights_io::{model_tensors, save_safetensors};
#[cfg(test)]
mod tests;

/// A named preset's backbone, read from `configs/<name>.toml` (tests and benches).
#[cfg(test)]
pub(crate) fn test_preset(name: &str) -> BackboneConfig {
    let path = format!("{}/../../configs/{name}.toml", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    BackboneConfig::from_model_toml(&text, &path).unwrap()
}
