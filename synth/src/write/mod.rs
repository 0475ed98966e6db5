//! Benchmark-layout writers (3DMatch text files, KITTI odometry files).
//!
//! Private to the generator: `d3former_common::io` had no 3DMatch / KITTI
//! writers when this was written; the formats match the official files (and
//! the real ones in `shared/data/real`) so the common readers take them as they are.

pub mod kitti;
pub mod threedmatch;

use crate::error::{Result, SynthError};
use std::path::Path;

pub(crate) fn write_text(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(|e| SynthError::io(path, e))
}

pub(crate) fn create_dir(path: &Path) -> Result<()> {
    std::fs::create_dir_all(path).map_err(|e| SynthError::io(path, e))
}
