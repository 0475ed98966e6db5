//! numpy arrays in and out: `(N, 3)` float32 / float64 clouds, checked the way the scan
//! readers check files (non-empty, finite), with `ValueError`s that name the row.

use d3former_common::PointCloud;
use numpy::ndarray::{Array2, ArrayView2};
use numpy::{
    IntoPyArray, PyArray2, PyArrayDescrMethods, PyReadonlyArray2, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

/// A cloud from any object `numpy.asarray` accepts, as float32 points.
///
/// # Shapes
/// `obj`: `(N, 3)`, N >= 1, float32 or float64.
pub fn cloud_from_numpy(what: &str, obj: &Bound<'_, PyAny>) -> PyResult<PointCloud> {
    let py = obj.py();
    let arr = py.import("numpy")?.call_method1("asarray", (obj,))?;
    let untyped = arr.cast::<PyUntypedArray>().map_err(|_| {
        PyTypeError::new_err(format!("{what}: expected a numpy array of shape (N, 3)"))
    })?;
    let shape = untyped.shape().to_vec();
    if shape.len() != 2 || shape[1] != 3 {
        return Err(PyValueError::new_err(format!(
            "{what}: expected shape (N, 3), got {shape:?}"
        )));
    }
    if shape[0] == 0 {
        return Err(PyValueError::new_err(format!(
            "{what}: the cloud holds no points"
        )));
    }
    let dtype = untyped.dtype();
    let points = if dtype.is_equiv_to(&numpy::dtype::<f32>(py)) {
        let a: PyReadonlyArray2<f32> = arr.extract()?;
        to_points(what, a.as_array(), |v| v)?
    } else if dtype.is_equiv_to(&numpy::dtype::<f64>(py)) {
        let a: PyReadonlyArray2<f64> = arr.extract()?;
        // `as f32` rounds to nearest, as the .npy / .ply readers of the command line do.
        to_points(what, a.as_array(), |v| v as f32)?
    } else {
        return Err(PyValueError::new_err(format!(
            "{what}: dtype {dtype} (expected float32 or float64)"
        )));
    };
    Ok(PointCloud::new(points))
}

fn to_points<T: Copy>(
    what: &str,
    a: ArrayView2<'_, T>,
    cast: impl Fn(T) -> f32,
) -> PyResult<Vec<[f32; 3]>> {
    let mut points = Vec::with_capacity(a.nrows());
    for (i, row) in a.outer_iter().enumerate() {
        let p = [cast(row[0]), cast(row[1]), cast(row[2])];
        if p.iter().any(|v| !v.is_finite()) {
            return Err(PyValueError::new_err(format!(
                "{what}: row {i} is not finite ({p:?})"
            )));
        }
        points.push(p);
    }
    Ok(points)
}

/// `(N, 3)` float32.
pub fn cloud_to_numpy<'py>(py: Python<'py>, cloud: &PointCloud) -> Bound<'py, PyArray2<f32>> {
    let flat: Vec<f32> = cloud.points.iter().flatten().copied().collect();
    let arr = Array2::from_shape_vec((cloud.len(), 3), flat).expect("3 values per point");
    arr.into_pyarray(py)
}
