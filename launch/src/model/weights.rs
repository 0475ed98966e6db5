//! Weight files: the expected tensor names and shapes of a config, and the
//! strict check of a safetensors file against them.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::sync::Mutex;

use candle_core::{DType, Device, Shape, Tensor};
use candle_nn::var_builder::SimpleBackend;
use candle_nn::VarBuilder;

use super::{Model, ModelConfig, ModelError};

/// A backend that records every requested `(name, shape)` and hands out zeros.
#[derive(Default)]
struct ShapeRecorder {
    seen: Mutex<BTreeMap<String, Vec<usize>>>,
}

impl SimpleBackend for ShapeRecorder {
    fn get(
        &self,
        s: Shape,
        name: &str,
        _h: candle_nn::Init,
        dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        if let Ok(mut m) = self.seen.lock() {
            m.insert(name.to_string(), s.dims().to_vec());
        }
        Tensor::zeros(s, dtype, dev)
    }

    fn get_unchecked(
        &self,
        name: &str,
        _dtype: DType,
        _dev: &Device,
    ) -> candle_core::Result<Tensor> {
        candle_core::bail!("cannot find tensor {name}")
    }

    fn contains_tensor(&self, _name: &str) -> bool {
        false
    }
}

/// The trainable tensors a config's model has, name -> shape (buffers such as
/// `*.kernel_points` are not listed).
pub fn expected_shapes(cfg: &ModelConfig) -> Result<BTreeMap<String, Vec<usize>>, ModelError> {
    let rec = std::sync::Arc::new(ShapeRecorder::default());
    let backend: Box<dyn SimpleBackend> = Box::new(ArcBackend(rec.clone()));
    let vb = VarBuilder::from_backend(backend, DType::F32, Device::Cpu);
    Model::new(vb, cfg)?;
    let seen = rec.seen.lock().map(|m| m.clone()).unwrap_or_default();
    Ok(seen)
}

struct ArcBackend(std::sync::Arc<ShapeRecorder>);

impl SimpleBackend for ArcBackend {
    fn get(
        &self,
        s: Shape,
        name: &str,
        h: candle_nn::Init,
        dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        self.0.get(s, name, h, dtype, dev)
    }
    fn get_unchecked(&self, name: &str, dtype: DType, dev: &Device) -> candle_core::Result<Tensor> {
        self.0.get_unchecked(name, dtype, dev)
    }
    fn contains_tensor(&self, name: &str) -> bool {
        self.0.contains_tensor(name)
    }
}

/// Reads a safetensors file and checks it against `cfg`: every expected tensor
/// present with its shape, nothing else except buffers (`*.kernel_points`).
pub fn read_checked(cfg: &ModelConfig, path: &Path) -> Result<HashMap<String, Tensor>, ModelError> {
    let tensors = candle_core::safetensors::load(path, &Device::Cpu).map_err(|e| {
        ModelError::WeightsFile {
            path: path.to_path_buf(),
            msg: e.to_string(),
        }
    })?;
    check_tensors(cfg, path, tensors)
}

/// [`read_checked`] on safetensors bytes; `path` names them in errors.
pub fn read_checked_bytes(
    cfg: &ModelConfig,
    path: &Path,
    bytes: &[u8],
) -> Result<HashMap<String, Tensor>, ModelError> {
    let tensors = candle_core::safetensors::load_buffer(bytes, &Device::Cpu).map_err(|e| {
        ModelError::WeightsFile {
            path: path.to_path_buf(),
            msg: e.to_string(),
        }
    })?;
    check_tensors(cfg, path, tensors)
}

fn check_tensors(
    cfg: &ModelConfig,
    path: &Path,
    tensors: HashMap<String, Tensor>,
) -> Result<HashMap<String, Tensor>, ModelError> {
    let expected = expected_shapes(cfg)?;
    for (name, shape) in &expected {
        match tensors.get(name) {
            None => {
                return Err(ModelError::MissingTensor {
                    path: path.to_path_buf(),
                    name: name.clone(),
                })
            }
            Some(t) if t.dims() != shape.as_slice() => {
                return Err(ModelError::ShapeMismatch {
                    path: path.to_path_buf(),
                    name: name.clone(),
                    expected: shape.clone(),
                    found: t.dims().to_vec(),
                })
            }
            Some(_) => {}
        }
    }
    let mut names: Vec<&String> = tensors.keys().collect();
    names.sort();
    for name in names {
        if !expected.contains_key(name) && !d3former_backbone::is_buffer(name) {
            return Err(ModelError::UnexpectedTensor {
                path: path.to_path_buf(),
                name: name.clone(),
                preset: cfg.name.clone(),
            });
        }
    }
    Ok(tensors)
}
