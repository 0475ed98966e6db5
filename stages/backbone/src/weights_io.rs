//! Weight files: safetensors holding the `VarMap`'s variables plus the buffers.

use std::collections::HashMap;
use std::path::Path;

use candle_core::Tensor;
use candle_nn::VarMap;

use crate::error::{BackboneError, Result};

/// Every variable of `varmap` plus `buffers` (e.g. [`crate::KpConvFpn::named_buffers`]).
pub fn model_tensors(varmap: &VarMap, buffers: &[(String, Tensor)]) -> HashMap<String, Tensor> {
    let mut out: HashMap<String, Tensor> = varmap
        .data()
        .lock()
        .map(|d| {
            d.iter()
                .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
                .collect()
        })
        .unwrap_or_default();
    for (k, t) in buffers {
        out.insert(k.clone(), t.clone());
    }
    out
}

/// Writes `tensors` as a safetensors file.
pub fn save_safetensors(path: &Path, tensors: &HashMap<String, Tensor>) -> Result<()> {
    candle_core::safetensors::save(tensors, path).map_err(|e| BackboneError::File {
        path: path.to_path_buf(),
        msg: e.to_string(),
    })
}
