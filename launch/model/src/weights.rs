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

/// Lower-case hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The checksum sidecar of a weights file: `FILE.sha256`, in `sha256sum`'s format.
pub fn checksum_path(path: &Path) -> std::path::PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(".sha256");
    name.into()
}

/// Writes `FILE.sha256` for `path` (`d3former train` does for every weights file it saves;
/// `sha256sum -c FILE.sha256` checks it too).
pub fn write_checksum(path: &Path) -> std::io::Result<()> {
    let hex = sha256_hex(&std::fs::read(path)?);
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    std::fs::write(checksum_path(path), format!("{hex}  {name}\n"))
}

/// Checks `bytes` against `expected` (hex); `record` says where `expected` came from.
pub fn verify_checksum(
    path: &Path,
    bytes: &[u8],
    expected: &str,
    record: &str,
) -> Result<(), ModelError> {
    let found = sha256_hex(bytes);
    if found.eq_ignore_ascii_case(expected.trim()) {
        Ok(())
    } else {
        Err(ModelError::Checksum {
            path: path.to_path_buf(),
            expected: expected.trim().to_ascii_lowercase(),
            found,
            record: record.to_string(),
        })
    }
}

/// The recorded checksum of `path` from its sidecar, if it has one.
fn sidecar(path: &Path) -> Result<Option<(String, String)>, ModelError> {
    let side = checksum_path(path);
    match std::fs::read_to_string(&side) {
        Ok(text) => {
            let hex = text
                .split_whitespace()
                .next()
                .unwrap_or_default()
                .to_string();
            Ok(Some((hex, side.display().to_string())))
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(ModelError::WeightsFile {
            path: side,
            msg: e.to_string(),
        }),
    }
}

/// Reads a safetensors file and checks it against `cfg`: every expected tensor
/// present with its shape, nothing else except buffers (`*.kernel_points`). A file with a
/// `.sha256` sidecar must match it.
pub fn read_checked(cfg: &ModelConfig, path: &Path) -> Result<HashMap<String, Tensor>, ModelError> {
    let bytes = std::fs::read(path).map_err(|e| ModelError::WeightsFile {
        path: path.to_path_buf(),
        msg: e.to_string(),
    })?;
    if let Some((hex, record)) = sidecar(path)? {
        verify_checksum(path, &bytes, &hex, &record)?;
    }
    read_checked_bytes(cfg, path, &bytes)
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
