//! What the benches of this crate share (a folder, so that cargo does not take it for a
//! bench of its own).

use std::path::PathBuf;

/// `shared/data`, found by walking up from the crate folder; `../shared/data` when no
/// folder above has one (the bench then fails on its first read, naming the path).
pub fn shared_data() -> PathBuf {
    let mut dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    loop {
        let cand = dir.join("shared/data");
        if cand.is_dir() {
            return cand;
        }
        if !dir.pop() {
            return PathBuf::from("../shared/data");
        }
    }
}
