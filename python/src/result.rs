//! What one registration returns to Python.

use std::collections::BTreeMap;

use d3former_model::Registration as RustRegistration;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2};
use pyo3::prelude::*;

/// The result of one registration (read-only attributes).
#[pyclass(module = "d3former", frozen)]
#[derive(Clone, Debug)]
pub struct Registration {
    /// Correspondence front end that ran: "fpfh" or "learned".
    #[pyo3(get)]
    pub method: String,
    /// Pose estimator that ran: "svd", "lgr" or "ransac".
    #[pyo3(get)]
    pub estimator: String,
    /// "indoor" or "outdoor" (given, or detected from the clouds' extent).
    #[pyo3(get)]
    pub scene: String,
    /// Correspondences handed to the estimator.
    #[pyo3(get)]
    pub num_correspondences: usize,
    /// Correspondences within the estimator's inlier threshold under the estimate.
    #[pyo3(get)]
    pub inliers: usize,
    /// Open3D's `fitness`: the fraction of source points with a target point strictly within
    /// `fitness_threshold_m` after alignment (whole clouds, as given).
    #[pyo3(get)]
    pub fitness: f64,
    /// Open3D's `inlier_rmse`: RMSE (metres) of those source points' nearest-target distances.
    #[pyo3(get)]
    pub inlier_rmse_m: f64,
    /// The distance threshold of `fitness` (0.05 m indoor, 0.3 m outdoor).
    #[pyo3(get)]
    pub fitness_threshold_m: f64,
    /// RMSE (metres) of the estimator's inlier correspondences.
    #[pyo3(get)]
    pub correspondence_inlier_rmse_m: f64,
    /// Wall time per stage in milliseconds (`describe_source` / `backbone_source`, ...,
    /// `match`, `pose`, `fitness`, `total`).
    #[pyo3(get)]
    pub timings_ms: BTreeMap<String, f64>,
    rows: [[f64; 4]; 4],
}

impl Registration {
    pub fn from_rust(reg: &RustRegistration, method: &str, estimator: &str, total_ms: f64) -> Self {
        let t = &reg.result.t_target_source;
        let mut rows = [[0.0; 4]; 4];
        for (r, row) in rows.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = t[(r, c)];
            }
        }
        let mut timings_ms: BTreeMap<String, f64> = reg.timings.0.iter().cloned().collect();
        timings_ms.insert("total".into(), total_ms);
        Registration {
            method: method.into(),
            estimator: estimator.into(),
            scene: reg.scene.name().into(),
            num_correspondences: reg.correspondences.len(),
            inliers: reg.result.num_inliers,
            fitness: reg.fit.fitness,
            inlier_rmse_m: reg.fit.inlier_rmse_m,
            fitness_threshold_m: reg.fit.threshold_m,
            correspondence_inlier_rmse_m: reg.result.inlier_rmse_m,
            timings_ms,
            rows,
        }
    }
}

#[pymethods]
impl Registration {
    /// The 4x4 rigid transform (float64) that maps source points into the target frame.
    #[getter(T_target_source)]
    fn t_target_source<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let flat: Vec<f64> = self.rows.iter().flatten().copied().collect();
        Array2::from_shape_vec((4, 4), flat)
            .expect("16 values")
            .into_pyarray(py)
    }

    fn __repr__(&self) -> String {
        format!(
            "Registration(method={:?}, estimator={:?}, scene={:?}, inliers={}, num_correspondences={}, fitness={:.4}, inlier_rmse_m={:.4}, total_ms={:.1})",
            self.method,
            self.estimator,
            self.scene,
            self.inliers,
            self.num_correspondences,
            self.fitness,
            self.inlier_rmse_m,
            self.timings_ms.get("total").copied().unwrap_or(0.0)
        )
    }
}
