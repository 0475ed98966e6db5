//! Importing PyTorch checkpoints (GeoTransformer's `.pth.tar`) onto a model's key paths.
//!
//! Reads the PyTorch zip format (`torch.save` since 1.6) with `candle_core::pickle`; the
//! state dict is taken from the top-level key `model` when there is one (GeoTransformer)
//! or is the top-level dict itself. Legacy (pre-1.6, non-zip) files are rejected with a
//! clear message: candle cannot read them.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use candle_core::{DType, Tensor};

use crate::error::{BackboneError, Result};

/// The outcome of mapping a checkpoint onto a model.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ImportReport {
    /// Model keys filled from the checkpoint.
    pub mapped: Vec<String>,
    /// Model keys absent from the checkpoint (kept at the model's initialisation).
    pub missing: Vec<String>,
    /// Checkpoint keys the model does not have (dropped).
    pub unexpected: Vec<String>,
    /// `(key, checkpoint shape, model shape)` of keys present in both with different shapes.
    pub mismatched: Vec<(String, Vec<usize>, Vec<usize>)>,
}

/// Reads every tensor of a PyTorch zip checkpoint, from its `model` entry when present.
pub fn read_torch_checkpoint(path: &Path) -> Result<Vec<(String, Tensor)>> {
    let err = |msg: String| BackboneError::File {
        path: path.to_path_buf(),
        msg,
    };
    let head = {
        use std::io::Read;
        let mut f = std::fs::File::open(path).map_err(|e| err(e.to_string()))?;
        let mut b = [0u8; 4];
        f.read_exact(&mut b)
            .map_err(|e| err(format!("too short for a checkpoint: {e}")))?;
        b
    };
    if &head != b"PK\x03\x04" {
        return Err(err(
            "not a PyTorch zip checkpoint (legacy pre-1.6 format is not supported: re-save it with \
             torch.save(torch.load(path), path) on torch >= 1.6)"
                .into(),
        ));
    }
    let with_key = candle_core::pickle::read_all_with_key(path, Some("model"));
    let tensors = match with_key {
        Ok(t) if !t.is_empty() => t,
        _ => candle_core::pickle::read_all(path).map_err(|e| err(e.to_string()))?,
    };
    if tensors.is_empty() {
        return Err(err("no tensors found in the checkpoint".into()));
    }
    Ok(tensors)
}

/// Maps checkpoint tensors onto `model` (key -> initialised tensor). Keys are matched
/// exactly after stripping a DataParallel `module.` prefix; values are converted to the
/// model tensor's dtype. Returns the merged tensors (checkpoint where mapped, the
/// model's own values where missing) and the report. Mismatched shapes are reported
/// and keep the model's value; callers should treat them as an error.
pub fn map_state_dict(
    checkpoint: Vec<(String, Tensor)>,
    model: &HashMap<String, Tensor>,
) -> Result<(HashMap<String, Tensor>, ImportReport)> {
    let mut report = ImportReport::default();
    let mut ckpt: BTreeMap<String, Tensor> = BTreeMap::new();
    for (k, t) in checkpoint {
        let k = k.strip_prefix("module.").map(str::to_string).unwrap_or(k);
        ckpt.insert(k, t);
    }
    let mut out = HashMap::with_capacity(model.len());
    let mut keys: Vec<&String> = model.keys().collect();
    keys.sort();
    for key in keys {
        let mine = &model[key];
        match ckpt.remove(key) {
            Some(t) if t.dims() == mine.dims() => {
                out.insert(key.clone(), t.to_dtype(mine.dtype())?);
                report.mapped.push(key.clone());
            }
            Some(t) => {
                report
                    .mismatched
                    .push((key.clone(), t.dims().to_vec(), mine.dims().to_vec()));
                out.insert(key.clone(), mine.clone());
            }
            None => {
                report.missing.push(key.clone());
                out.insert(key.clone(), mine.clone());
            }
        }
    }
    report.unexpected = ckpt.into_keys().collect();
    Ok((out, report))
}

/// Converts every tensor to f32 (what the d3former models run in).
pub fn to_f32(tensors: HashMap<String, Tensor>) -> Result<HashMap<String, Tensor>> {
    tensors
        .into_iter()
        .map(|(k, t)| Ok((k, t.to_dtype(DType::F32)?)))
        .collect()
}
