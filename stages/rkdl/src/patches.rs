//! Patches: every dense point belongs to its nearest superpoint; a patch keeps
//! the `K` nearest assigned points, padded with the index `n_dense` (docs/method.md §9,
//! GeoTransformer's `point_to_node_partition`).

use d3former_common::geometry::{nearest_batch, KdTree3};

use crate::RkdlError;

/// The patch partition of one cloud.
///
/// # Shapes
/// `knn`: `[n_s, K]` dense indices (padding `n_dense`), nearest first;
/// `knn_mask`: `[n_s, K]`; `node_mask`: `[n_s]` (superpoint has >= 1 point).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Patches {
    pub k: usize,
    pub n_dense: usize,
    pub knn: Vec<u32>,
    pub knn_mask: Vec<bool>,
    pub node_mask: Vec<bool>,
}

impl Patches {
    pub fn row(&self, s: usize) -> (&[u32], &[bool]) {
        (
            &self.knn[s * self.k..(s + 1) * self.k],
            &self.knn_mask[s * self.k..(s + 1) * self.k],
        )
    }

    /// Number of valid points of patch `s`.
    pub fn count(&self, s: usize) -> usize {
        self.row(s).1.iter().filter(|m| **m).count()
    }
}

/// # Shapes
/// `superpoints`: `[n_s, 3]`, `dense`: `[n_d, 3]` -> [`Patches`] `[n_s, k]`.
pub fn point_to_node_partition(
    superpoints: &[[f32; 3]],
    dense: &[[f32; 3]],
    k: usize,
) -> Result<Patches, RkdlError> {
    let n_s = superpoints.len();
    let mut members: Vec<Vec<(f32, u32)>> = vec![Vec::new(); n_s];
    if n_s > 0 && !dense.is_empty() {
        let tree = KdTree3::new(superpoints)?;
        for (p, (d2, s)) in nearest_batch(&tree, dense).into_iter().enumerate() {
            members[s as usize].push((d2, p as u32));
        }
    }
    let pad = dense.len() as u32;
    let mut out = Patches {
        k,
        n_dense: dense.len(),
        knn: Vec::with_capacity(n_s * k),
        knn_mask: Vec::with_capacity(n_s * k),
        node_mask: Vec::with_capacity(n_s),
    };
    for m in &mut members {
        m.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        out.node_mask.push(!m.is_empty());
        for slot in 0..k {
            match m.get(slot) {
                Some(&(_, p)) => {
                    out.knn.push(p);
                    out.knn_mask.push(true);
                }
                None => {
                    out.knn.push(pad);
                    out.knn_mask.push(false);
                }
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_assignment_truncation_and_padding() {
        let sp = [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [50.0, 0.0, 0.0]];
        let dense = [
            [1.0, 0.0, 0.0],
            [0.5, 0.0, 0.0],
            [9.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [6.0, 0.0, 0.0],
        ];
        let p = point_to_node_partition(&sp, &dense, 2).unwrap();
        // Superpoint 0 owns points 1 (0.5), 0 (1.0), 3 (2.0): keeps the 2 nearest.
        assert_eq!(p.row(0), (&[1u32, 0][..], &[true, true][..]));
        // Superpoint 1 owns 2 (9.0) and 4 (6.0, nearer to 10 than to 0).
        assert_eq!(p.row(1), (&[2u32, 4][..], &[true, true][..]));
        assert_eq!(p.row(2), (&[5u32, 5][..], &[false, false][..]));
        assert_eq!(p.node_mask, vec![true, true, false]);
    }
}
