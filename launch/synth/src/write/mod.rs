//! Small file helpers; the benchmark files themselves are written with
//! `d3former_common::io` (the readers `d3former eval` uses take them as they are).

use crate::error::{Result, SynthError};
use d3former_common::io::ScanError;
use std::path::Path;

pub(crate) fn write_text(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(|e| SynthError::io(path, e))
}

pub(crate) fn create_dir(path: &Path) -> Result<()> {
    std::fs::create_dir_all(path).map_err(|e| SynthError::io(path, e))
}

/// Wraps a common-I/O error with the file it concerns.
pub(crate) fn scan(path: &Path) -> impl FnOnce(ScanError) -> SynthError + '_ {
    move |source| SynthError::Scan {
        path: path.to_path_buf(),
        source,
    }
}
