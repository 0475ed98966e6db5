//! RKDL's training forward (GeoTransformer's fine-matching training branch): the patches of
//! given superpoint pairs (the ground-truth pairs, not predicted matches), their dense
//! feature scores and the differentiable Sinkhorn ([`log_optimal_transport_t`]), so that the
//! fine loss reaches the dense features and the slack `alpha`. Inference is
//! [`Rkdl::forward`], on the same patches and the same Sinkhorn iterations without a graph.

use candle_core::{Device, Tensor};

use crate::matcher::Rkdl;
use crate::patches::Patches;
use crate::sinkhorn_candle::log_optimal_transport_t;
use crate::RkdlError;

/// One cloud's side of a batch of patch pairs.
///
/// # Shapes
/// `dense_feats`: `[n_d, c]` (the graph kept); `nodes`: `[p]` superpoint ids into `patches`.
pub struct PatchSide<'a> {
    pub dense_feats: &'a Tensor,
    pub patches: &'a Patches,
    pub nodes: &'a [u32],
}

impl PatchSide<'_> {
    /// The `[p, k]` validity masks of the side's patches, row-major.
    fn masks(&self) -> Vec<bool> {
        self.nodes
            .iter()
            .flat_map(|&j| self.patches.row(j as usize).1.iter().copied())
            .collect()
    }

    /// The patch rows' features `[p, k, c]`; padding rows (index `n_d`) read zeros.
    fn feats(&self) -> Result<Tensor, RkdlError> {
        let f = self.dense_feats;
        let padded = Tensor::cat(&[f, &f.zeros_like()?.narrow(0, 0, 1)?], 0)?;
        let k = self.patches.k;
        let idx: Vec<u32> = self
            .nodes
            .iter()
            .flat_map(|&j| self.patches.row(j as usize).0.iter().copied())
            .collect();
        let idx = Tensor::from_vec(idx, self.nodes.len() * k, f.device())?;
        Ok(padded
            .index_select(&idx, 0)?
            .reshape((self.nodes.len(), k, f.dim(1)?))?)
    }
}

/// What [`Rkdl::forward_train`] gives for a batch of patch pairs.
///
/// # Shapes
/// `log_assign`: `[p, k + 1, k + 1]`; `target_masks`, `source_masks`: `[p * k]` (the
/// patches' validity masks, row-major, as the fine loss's labels need them).
pub struct PatchAssignment {
    pub log_assign: Tensor,
    pub target_masks: Vec<bool>,
    pub source_masks: Vec<bool>,
}

impl Rkdl {
    /// The log assignment of each pair `(target.nodes[i], source.nodes[i])`'s patches, rows =
    /// target patch points, with the learnable slack row and column, and the masks it used.
    ///
    /// # Shapes
    /// `target.nodes`, `source.nodes`: `[p]` -> `log_assign`: `[p, k + 1, k + 1]`.
    pub fn forward_train(
        &self,
        target: &PatchSide<'_>,
        source: &PatchSide<'_>,
    ) -> Result<PatchAssignment, RkdlError> {
        let (p, k) = (target.nodes.len(), self.config().num_points_in_patch);
        if source.nodes.len() != p || target.patches.k != k || source.patches.k != k {
            return Err(RkdlError::Config {
                reason: format!(
                    "training pairs: {p} target / {} source nodes, patches of {} / {} points, \
                     the config says {k}",
                    source.nodes.len(),
                    target.patches.k,
                    source.patches.k
                ),
            });
        }
        let c = target.dense_feats.dim(1)?;
        let (ft, fs) = (target.feats()?, source.feats()?); // [p, k, c]
        let scores = (ft.matmul(&fs.transpose(1, 2)?.contiguous()?)? / (c as f64).sqrt())?; // [p, k, k]
        let as_u8 = |m: &[bool]| {
            Tensor::from_vec(
                m.iter().map(|&b| u8::from(b)).collect::<Vec<u8>>(),
                (p, k),
                &Device::Cpu,
            )
        };
        let (target_masks, source_masks) = (target.masks(), source.masks());
        let log_assign = log_optimal_transport_t(
            &scores,
            &as_u8(&target_masks)?,
            &as_u8(&source_masks)?,
            self.alpha(),
            self.config().num_sinkhorn_iterations,
        )?;
        Ok(PatchAssignment {
            log_assign,
            target_masks,
            source_masks,
        })
    }
}
