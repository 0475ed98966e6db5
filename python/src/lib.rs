//! `d3former` for Python: register numpy point clouds with the same code (and the same bits)
//! as the `d3former` command line.
//!
//! The native module is `d3former._d3former`; `python/d3former/__init__.py` re-exports it
//! and `__init__.pyi` types it. Every call that computes releases the GIL.

mod arrays;
mod errors;
mod options;
mod registrar;
mod result;

use std::path::PathBuf;

use pyo3::prelude::*;

use crate::errors::to_py_err;
use crate::registrar::Registrar;
use crate::result::Registration;

/// Registers `source` onto `target`: `T_target_source` maps source points into the target
/// frame (metres).
///
/// # Shapes
/// `source` `(N, 3)`, `target` `(M, 3)`, float32 or float64; the result's
/// `T_target_source` is `(4, 4)` float64.
#[pyfunction]
#[pyo3(signature = (source, target, method = "fpfh", estimator = "ransac", voxel_size = None, samples = None,
                    model = None, seed = 0, *, preset = None, scene = None, ransac_iters = 50_000))]
#[allow(clippy::too_many_arguments)]
fn register(
    py: Python<'_>,
    source: &Bound<'_, PyAny>,
    target: &Bound<'_, PyAny>,
    method: &str,
    estimator: &str,
    voxel_size: Option<f32>,
    samples: Option<usize>,
    model: Option<PathBuf>,
    seed: u64,
    preset: Option<String>,
    scene: Option<String>,
    ransac_iters: usize,
) -> PyResult<Registration> {
    let opts = options::options(
        method,
        estimator,
        voxel_size,
        samples,
        model,
        seed,
        preset,
        scene,
        ransac_iters,
    )?;
    Registrar::new(opts).register(py, source, target)
}

/// Reads a scan file (.ply, .pcd, .bin KITTI velodyne, .npy) as an `(N, 3)` float32 array.
#[pyfunction]
fn read_cloud<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, numpy::PyArray2<f32>>> {
    let cloud = py
        .detach(|| d3former_common::io::read_cloud(&path))
        .map_err(|e| to_py_err(&anyhow::Error::new(e)))?;
    Ok(arrays::cloud_to_numpy(py, &cloud))
}

#[pymodule]
fn _d3former(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(register, m)?)?;
    m.add_function(wrap_pyfunction!(read_cloud, m)?)?;
    m.add_class::<Registrar>()?;
    m.add_class::<Registration>()?;
    m.add(
        "RegistrationError",
        m.py().get_type::<errors::RegistrationError>(),
    )?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
