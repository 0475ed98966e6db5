//! `d3former.Registrar`: the options (and, for the learned method, the model) loaded once,
//! then any number of pairs registered with them.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use d3former_model::{Registrar as RustRegistrar, Scene};
use pyo3::prelude::*;

use crate::arrays::cloud_from_numpy;
use crate::errors::to_py_err;
use crate::options::{options, PyOptions};
use crate::result::Registration;

/// A configured registration front end + estimator for many pairs. The model of
/// `method="learned"` is loaded once per scene kind (the scene picks the default preset)
/// and kept; `register` releases the GIL while it computes, so threads can share one
/// `Registrar`.
#[pyclass(module = "d3former", frozen)]
pub struct Registrar {
    opts: PyOptions,
    /// One Rust registrar per scene kind seen so far (at most two).
    by_scene: Mutex<HashMap<Scene, Arc<RustRegistrar>>>,
}

impl Registrar {
    /// A registrar for checked options ([`crate::options::options`]); nothing is loaded yet.
    pub fn new(opts: PyOptions) -> Self {
        Registrar {
            opts,
            by_scene: Mutex::new(HashMap::new()),
        }
    }

    /// The Rust registrar for `scene`, made (model loaded) on first use.
    fn for_scene(&self, scene: Scene) -> anyhow::Result<Arc<RustRegistrar>> {
        let mut cache = self.by_scene.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(r) = cache.get(&scene) {
            return Ok(Arc::clone(r));
        }
        let r = Arc::new(RustRegistrar::new(&self.opts.opts, scene)?);
        cache.insert(scene, Arc::clone(&r));
        Ok(r)
    }

    pub fn register(
        &self,
        py: Python<'_>,
        source: &Bound<'_, PyAny>,
        target: &Bound<'_, PyAny>,
    ) -> PyResult<Registration> {
        let source = cloud_from_numpy("source", source)?;
        let target = cloud_from_numpy("target", target)?;
        let opts = &self.opts;
        let start = Instant::now();
        let reg = py
            .detach(|| {
                let scene = opts.opts.scene_for(&source, &target);
                self.for_scene(scene)?
                    .register(&source, &target, opts.fpfh_samples)
            })
            .map_err(|e| to_py_err(&e))?;
        let total_ms = start.elapsed().as_secs_f64() * 1e3;
        Ok(Registration::from_rust(
            &reg,
            opts.opts.method.name(),
            opts.opts.estimator.name(),
            total_ms,
        ))
    }
}

#[pymethods]
impl Registrar {
    #[new]
    #[pyo3(signature = (method = "fpfh", estimator = "ransac", voxel_size = None, samples = None, model = None,
                        seed = 0, *, preset = None, scene = None, ransac_iters = 50_000))]
    #[allow(clippy::too_many_arguments)]
    fn py_new(
        method: &str,
        estimator: &str,
        voxel_size: Option<f32>,
        samples: Option<usize>,
        model: Option<PathBuf>,
        seed: u64,
        preset: Option<String>,
        scene: Option<String>,
        ransac_iters: usize,
    ) -> PyResult<Self> {
        let r = Self::new(options(
            method,
            estimator,
            voxel_size,
            samples,
            model,
            seed,
            preset,
            scene,
            ransac_iters,
        )?);
        // A model that cannot be loaded fails here, not at the first pair.
        if let Some(scene) = r.opts.opts.scene {
            r.for_scene(scene).map_err(|e| to_py_err(&e))?;
        }
        Ok(r)
    }

    /// Registers `source` onto `target` (`(N, 3)` / `(M, 3)` float32 or float64 arrays).
    #[pyo3(name = "register")]
    fn py_register(
        &self,
        py: Python<'_>,
        source: &Bound<'_, PyAny>,
        target: &Bound<'_, PyAny>,
    ) -> PyResult<Registration> {
        self.register(py, source, target)
    }

    /// The method this registrar runs ("fpfh" or "learned").
    #[getter]
    fn method(&self) -> &'static str {
        self.opts.opts.method.name()
    }

    /// The pose estimator it runs ("svd", "lgr" or "ransac").
    #[getter]
    fn estimator(&self) -> &'static str {
        self.opts.opts.estimator.name()
    }

    fn __repr__(&self) -> String {
        format!(
            "Registrar(method={:?}, estimator={:?})",
            self.method(),
            self.estimator()
        )
    }
}
