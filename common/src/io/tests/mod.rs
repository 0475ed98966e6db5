//! Tests of the readers on `shared/data` and on broken files made here.

/// Asserts that a [`ScanError`](crate::io::ScanError) is the variant named and that the
/// fields named equal the values given (the other fields are not checked), printing the
/// error when it is not: one line a broken file, where `matches!` took eight.
macro_rules! assert_err {
    ($err:expr, $variant:ident $(, $field:ident: $want:expr)* $(,)?) => {
        match $err {
            crate::io::ScanError::$variant { $($field,)* .. } => {
                $(assert_eq!($field, $want, "{}", stringify!($field));)*
            }
            e => panic!("expected {}, got {e}", stringify!($variant)),
        }
    };
}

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

use crate::io::{read_cloud, Result, ScanError};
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

/// Writes `bytes` as `name` in `dir`, reads the file with `read` and returns the error it
/// must give, after checking that the error names that file, as every [`ScanError`] must.
pub fn read_err<T: std::fmt::Debug>(
    dir: &tempfile::TempDir,
    name: &str,
    bytes: &[u8],
    read: impl FnOnce(&Path) -> Result<T>,
) -> ScanError {
    let p = put(dir, name, bytes);
    let e = read(&p).expect_err(name);
    assert_eq!(e.path(), p, "{e}");
    e
}

/// [`read_err`] with [`read_cloud`], which picks the reader by the extension of `name`.
pub fn cloud_err(dir: &tempfile::TempDir, name: &str, bytes: &[u8]) -> ScanError {
    read_err(dir, name, bytes, |p| read_cloud(p))
}
