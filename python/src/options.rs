//! The keyword arguments of `register` / `Registrar` as the command line's
//! `RegisterOptions`, checked as `d3former register` checks its flags.

use std::path::PathBuf;
use std::str::FromStr;

use d3former_model::{Method, RegisterOptions, Scene};
use d3former_pose::Estimator;
use pyo3::exceptions::PyValueError;
use pyo3::PyResult;

/// What one `Registrar` registers with.
#[derive(Clone, Debug)]
pub struct PyOptions {
    pub opts: RegisterOptions,
    /// FPFH: keep a seeded random subset of this many correspondences (`--samples`).
    pub fpfh_samples: Option<usize>,
}

#[allow(clippy::too_many_arguments)]
pub fn options(
    method: &str,
    estimator: &str,
    voxel_size: Option<f32>,
    samples: Option<usize>,
    model: Option<PathBuf>,
    seed: u64,
    preset: Option<String>,
    scene: Option<String>,
    ransac_iters: usize,
) -> PyResult<PyOptions> {
    let bad = |m: String| PyValueError::new_err(m);
    let method = Method::from_str(method).map_err(|e| bad(e.to_string()))?;
    let estimator = Estimator::from_str(estimator).map_err(|e| bad(e.to_string()))?;
    let scene = match scene.as_deref() {
        None => None,
        Some("indoor") => Some(Scene::Indoor),
        Some("outdoor") => Some(Scene::Outdoor),
        Some(other) => {
            return Err(bad(format!(
                "unknown scene {other:?} (expected indoor or outdoor)"
            )))
        }
    };
    if let Some(v) = voxel_size {
        if !(v.is_finite() && v > 0.0) {
            return Err(bad(format!(
                "voxel_size must be a positive number, got {v}"
            )));
        }
    }
    if ransac_iters == 0 {
        return Err(bad("ransac_iters must be at least 1".into()));
    }
    if samples == Some(0) {
        return Err(bad("samples must be at least 1".into()));
    }
    let opts = RegisterOptions {
        method,
        estimator,
        scene,
        voxel_size_m: voxel_size,
        ransac_iters,
        seed,
        model,
        preset,
        samples: samples.unwrap_or(RegisterOptions::default().samples),
        // FPFH's nearest-neighbour mode (auto) and the preset's superpoint budget, as the CLI's
        // defaults.
        ..RegisterOptions::default()
    };
    let fpfh_samples = samples.filter(|_| method == Method::Fpfh);
    Ok(PyOptions { opts, fpfh_samples })
}
