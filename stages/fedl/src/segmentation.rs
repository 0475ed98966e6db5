//! Saliency-guided segmentation (docs/method.md §7): the top `salient_fraction` of
//! each cloud's superpoints by D3Feat saliency (§6) of the backbone's superpoint
//! features, normalised over both clouds, are salient.

use candle_core::{DType, Tensor};
use d3former_common::geometry::NeighborTable;
use d3former_common::saliency::{pair_saliency, top_fraction_mask};

use crate::FedlError;

/// Saliency scores and masks of both clouds.
#[derive(Clone, Debug, PartialEq)]
pub struct Segmentation {
    /// `[n_s]`, `[n_t]` saliency scores.
    pub src_scores: Vec<f32>,
    pub tgt_scores: Vec<f32>,
    /// `[n_s]`, `[n_t]` masks, true = salient.
    pub src_salient: Vec<bool>,
    pub tgt_salient: Vec<bool>,
}

/// # Shapes
/// `src_feats`: `[n_s, c]` with `src_nbrs` `[n_s, k]` over the same superpoints;
/// likewise for the target.
pub fn salient_masks(
    src_feats: &Tensor,
    src_nbrs: &NeighborTable,
    tgt_feats: &Tensor,
    tgt_nbrs: &NeighborTable,
    fraction: f32,
) -> Result<Segmentation, FedlError> {
    let c = src_feats.dim(1)?;
    let flat = |t: &Tensor| t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>();
    let (fs, ft) = (flat(src_feats)?, flat(tgt_feats)?);
    let (src_scores, tgt_scores) = pair_saliency((&fs, src_nbrs), (&ft, tgt_nbrs), c)?;
    Ok(Segmentation {
        src_salient: top_fraction_mask(&src_scores, fraction),
        tgt_salient: top_fraction_mask(&tgt_scores, fraction),
        src_scores,
        tgt_scores,
    })
}
