//! Rust errors as Python exceptions, with the command line's messages
//! (`d3former_model::one_line`): a failed registration (the CLI's exit 1) is a
//! [`RegistrationError`]; a missing file an `OSError` (`FileNotFoundError`, ...); any other
//! bad input (the CLI's exit 2) a `ValueError`.

use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::PyErr;

pyo3::create_exception!(
    d3former,
    RegistrationError,
    PyRuntimeError,
    "The inputs were valid but no transform was found (the command line's exit code 1); the message says why."
);

pub fn to_py_err(err: &anyhow::Error) -> PyErr {
    let msg = d3former_model::one_line(err);
    if d3former_model::exit_code(err) == 1 {
        return RegistrationError::new_err(msg);
    }
    if let Some(io) = err.chain().find_map(|e| e.downcast_ref::<std::io::Error>()) {
        // The errno picks the OSError subclass (FileNotFoundError, PermissionError, ...).
        if let Some(code) = io.raw_os_error() {
            return PyOSError::new_err((code, msg));
        }
        return PyOSError::new_err(msg);
    }
    PyValueError::new_err(msg)
}
