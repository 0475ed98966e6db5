//! Point correspondences: what matching stages (RKDL, FPFH) hand to the pose stage.

use serde::{Deserialize, Serialize};

/// A set of putative correspondences `src[i] <-> tgt[i]`.
///
/// # Shapes
/// `src`, `tgt`: `[n, 3]`; `weights`: `[n]` (match confidence, >= 0);
/// `patch`: `[n]`, the index of the superpoint match each correspondence came from
/// (all zero when the matcher has no patches, e.g. FPFH).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Correspondences {
    pub src: Vec<[f32; 3]>,
    pub tgt: Vec<[f32; 3]>,
    pub weights: Vec<f32>,
    pub patch: Vec<u32>,
}

impl Correspondences {
    pub fn len(&self) -> usize {
        self.src.len()
    }

    pub fn is_empty(&self) -> bool {
        self.src.is_empty()
    }

    /// Appends one correspondence.
    pub fn push(&mut self, src: [f32; 3], tgt: [f32; 3], weight: f32, patch: u32) {
        self.src.push(src);
        self.tgt.push(tgt);
        self.weights.push(weight);
        self.patch.push(patch);
    }

    /// True when all four columns have the same length.
    pub fn is_consistent(&self) -> bool {
        let n = self.src.len();
        self.tgt.len() == n && self.weights.len() == n && self.patch.len() == n
    }
}
