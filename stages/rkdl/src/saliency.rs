//! RKDL's saliency scores: D3Feat saliency of the dense features (docs/method.md §6,
//! normalised over both clouds) and superpoint saliency as the patch mean.

use candle_core::{DType, Tensor};
use d3former_common::geometry::NeighborTable;
use d3former_common::saliency::pair_saliency;

use crate::patches::Patches;
use crate::RkdlError;

/// Dense saliency of both clouds.
///
/// # Shapes
/// `src_feats`: `[n_s, c]`, `src_nbrs`: `[n_s, k]` -> (`[n_s]`, `[n_t]`).
pub fn dense_saliency(
    src_feats: &Tensor,
    src_nbrs: &NeighborTable,
    tgt_feats: &Tensor,
    tgt_nbrs: &NeighborTable,
) -> Result<(Vec<f32>, Vec<f32>), RkdlError> {
    let c = src_feats.dim(1)?;
    let flat = |t: &Tensor| t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>();
    let (fs, ft) = (flat(src_feats)?, flat(tgt_feats)?);
    Ok(pair_saliency((&fs, src_nbrs), (&ft, tgt_nbrs), c)?)
}

/// Mean dense saliency of each patch's valid points (0 for empty patches).
///
/// # Shapes
/// `dense`: `[n_d]` -> `[n_s]`.
pub fn patch_saliency(patches: &Patches, dense: &[f32]) -> Vec<f32> {
    let n_s = patches.node_mask.len();
    (0..n_s)
        .map(|s| {
            let (idx, mask) = patches.row(s);
            let (mut sum, mut cnt) = (0.0f32, 0usize);
            for (&i, &m) in idx.iter().zip(mask) {
                if m {
                    sum += dense[i as usize];
                    cnt += 1;
                }
            }
            if cnt == 0 {
                0.0
            } else {
                sum / cnt as f32
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patch_mean_skips_padding() {
        let p = Patches {
            k: 3,
            n_dense: 3,
            knn: vec![0, 2, 3, 3, 3, 3],
            knn_mask: vec![true, true, false, false, false, false],
            node_mask: vec![true, false],
        };
        assert_eq!(patch_saliency(&p, &[1.0, 5.0, 3.0]), vec![2.0, 0.0]);
    }
}
