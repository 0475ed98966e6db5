//! Tests of the readers on `shared/data` and on broken files made here.

mod gt;
mod kitti;
mod layout;
mod laz;
mod npy;
mod pcd;
mod pcd_lzf;
mod ply;
mod robust;
mod transform;

use std::path::{Path, PathBuf};

/// `shared/data`, found by walking up from the crate folder.
pub fn data_dir() -> PathBuf {
    let mut dir = Some(Path::new(env!("CARGO_MANIFEST_DIR")));
    while let Some(d) = dir {
        let cand = d.join("shared").join("data");
        if cand.is_dir() {
            return cand;
        }
        dir = d.parent();
    }
    panic!("no shared/data above {}", env!("CARGO_MANIFEST_DIR"));
}

/// Writes `bytes` as `name` in `dir`.
pub fn put(dir: &tempfile::TempDir, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.path().join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

pub fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}
