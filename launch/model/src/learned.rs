//! The learned (D3Former) registration path, stage by stage: the same stage
//! functions the multi-process pipeline calls, plus an in-process convenience.
//!
//! ```text
//! PointCloud ─► backbone_stage ─► BackboneOutput ─┐ (per cloud)
//!                                                 ├─► fedl_stage ─► FedlOutput ─► rkdl_stage ─► Correspondences
//! PointCloud ─► backbone_stage ─► BackboneOutput ─┘
//! ```
//!
//! Preprocessing: each cloud is voxelised at the preset's `init_voxel_size`; when
//! more than `point_limit` voxels remain, a seeded random subset of `point_limit`
//! of them is kept (`geometry::limit_points` with `subsample_seed`; training uses the
//! same function), then the pyramid is built. Inference never reads GT.

use anyhow::{Context, Result};
use candle_core::{Device, Tensor};
use d3former_backbone::{BackboneOutput, KpConvFpn, PyramidTensors};
use d3former_common::geometry::build_pyramid;
use d3former_common::geometry::{limit_points, voxel_downsample, NeighborTable, Pyramid};
use d3former_common::{profile, PointCloud};
use d3former_fedl::{salient_masks, Fedl, FedlInput, Segmentation};
use d3former_rkdl::{Rkdl, RkdlCloud, RkdlOutput};

use crate::{Model, ModelConfig};

/// What describing a cloud needs of a model: its configuration (preprocessing, pyramid,
/// superpoint budget) and the backbone. The whole [`Model`] is one; the pipeline's
/// `backbone` process holds a [`crate::registration::BackboneStage`], the backbone alone.
pub trait CloudModel {
    fn config(&self) -> &ModelConfig;
    fn backbone(&self) -> &KpConvFpn;
}

impl CloudModel for Model {
    fn config(&self) -> &ModelConfig {
        &self.cfg
    }
    fn backbone(&self) -> &KpConvFpn {
        &self.backbone
    }
}

/// FEDL's output for one pair.
#[derive(Clone, Debug)]
pub struct FedlOutput {
    /// `[n_s, c]` / `[n_t, c]` L2-normalised superpoint features.
    pub src_feats: Tensor,
    pub tgt_feats: Tensor,
    /// The saliency segmentation that guided the intra attention.
    pub segmentation: Segmentation,
}

/// Voxelises at the preset size and enforces `point_limit` (seeded, documented above).
///
/// # Shapes
/// `[n, 3]` -> `[min(n_voxels, point_limit), 3]`.
pub fn preprocess(model: &impl CloudModel, cloud: &PointCloud) -> Result<Vec<[f32; 3]>> {
    let voxel = model.config().pyramid().init_voxel_size;
    let pts = voxel_downsample(&cloud.points, voxel)
        .context("voxelising the input")?
        .points;
    Ok(match model.config().point_limit {
        Some(limit) => limit_points(pts, limit, model.config().subsample_seed),
        None => pts,
    })
}

/// Preprocessing + pyramid of one cloud.
pub fn cloud_pyramid(model: &impl CloudModel, cloud: &PointCloud) -> Result<Pyramid> {
    let _span = profile::span("pyramid");
    let pts = preprocess(model, cloud)?;
    build_pyramid(&pts, model.config().pyramid()).context("building the pyramid")
}

/// The backbone on a built pyramid.
pub fn backbone_on_pyramid(model: &impl CloudModel, pyramid: &Pyramid) -> Result<BackboneOutput> {
    let _span = profile::span("backbone");
    let input = PyramidTensors::new(pyramid, &Device::Cpu)?;
    Ok(model.backbone().forward_inference(&input)?)
}

/// The saliency segmentation of a pair from its two backbone outputs (one `fedl.segmentation`
/// span): what inference, and training with either segmenting backbone, give FEDL.
pub(crate) fn segment_pair(
    src: &BackboneOutput,
    tgt: &BackboneOutput,
    salient_fraction: f32,
) -> Result<Segmentation> {
    let _span = profile::span("fedl.segmentation");
    Ok(salient_masks(
        &src.superpoint_feats,
        &src.superpoint_neighbors,
        &tgt.superpoint_feats,
        &tgt.superpoint_neighbors,
        salient_fraction,
    )?)
}

/// FEDL's input for one cloud: its backbone superpoints and features with their saliency.
pub(crate) fn fedl_input<'a>(b: &'a BackboneOutput, salient: &'a [bool]) -> FedlInput<'a> {
    FedlInput {
        points: &b.superpoints,
        feats: &b.superpoint_feats,
        salient,
    }
}

/// Saliency segmentation + the FEDL transformer for one pair.
///
/// # Shapes
/// superpoint feats `[n_s, c_s]`, `[n_t, c_s]` -> `[n_s, c]`, `[n_t, c]`.
pub fn fedl_stage(fedl: &Fedl, src: &BackboneOutput, tgt: &BackboneOutput) -> Result<FedlOutput> {
    let _span = profile::span("fedl");
    let seg = segment_pair(src, tgt, fedl.config().salient_fraction)?;
    let (src_feats, tgt_feats) = fedl.forward(
        fedl_input(src, &seg.src_salient),
        fedl_input(tgt, &seg.tgt_salient),
    )?;
    Ok(FedlOutput {
        src_feats,
        tgt_feats,
        segmentation: seg,
    })
}

/// [`rkdl_with_neighbors`] on FEDL's two feature tensors alone (what the pipeline's `fedl`
/// process publishes; the segmentation is not needed here).
pub fn rkdl_on_feats(
    rkdl: &Rkdl,
    (src_feats, tgt_feats): (&Tensor, &Tensor),
    src: (&BackboneOutput, &NeighborTable),
    tgt: (&BackboneOutput, &NeighborTable),
    samples: usize,
) -> Result<RkdlOutput> {
    fn cloud<'a>(b: &'a BackboneOutput, f: &'a Tensor, nb: &'a NeighborTable) -> RkdlCloud<'a> {
        RkdlCloud {
            superpoints: &b.superpoints,
            superpoint_feats: f,
            dense_points: &b.dense_points,
            dense_feats: &b.dense_feats,
            dense_neighbors: nb,
        }
    }
    let _span = profile::span("rkdl");
    Ok(rkdl.forward(
        cloud(src.0, src_feats, src.1),
        cloud(tgt.0, tgt_feats, tgt.1),
        samples,
    )?)
}

/// One cloud as the learned path's per-pair stages take it: the backbone's output (after
/// the superpoint budget) and its dense level's radius neighbours.
#[derive(Clone, Debug)]
pub struct LearnedCloud {
    pub backbone: BackboneOutput,
    pub dense_neighbors: NeighborTable,
}

/// The per-cloud half of inference: preprocessing, pyramid, backbone, then the superpoint
/// budget (`max_superpoints`, else the preset's). `register`, `eval`, the pipeline's
/// `backbone` process and training's validation all describe a cloud with this.
pub fn describe_learned(
    model: &impl CloudModel,
    cloud: &PointCloud,
    max_superpoints: Option<usize>,
) -> Result<LearnedCloud> {
    let pyramid = cloud_pyramid(model, cloud)?;
    let backbone = backbone_on_pyramid(model, &pyramid).context("backbone failed")?;
    let cap = max_superpoints.or(model.config().max_superpoints);
    let _span = profile::span("superpoint_budget");
    let backbone = apply_superpoint_budget(backbone, cap, model.config().subsample_seed)
        .context("superpoint budget")?;
    let dense_neighbors = pyramid.levels[backbone.dense_level].neighbors.clone();
    Ok(LearnedCloud {
        backbone,
        dense_neighbors,
    })
}

/// The per-pair half of inference: FEDL, then RKDL with the Table 1 plan of `samples`;
/// everything RKDL produced (superpoint matches, patches, dense saliency).
pub fn match_learned(
    model: &Model,
    source: &LearnedCloud,
    target: &LearnedCloud,
    samples: usize,
) -> Result<RkdlOutput> {
    let fedl =
        fedl_stage(&model.fedl, &source.backbone, &target.backbone).context("FEDL failed")?;
    rkdl_on_feats(
        &model.rkdl,
        (&fedl.src_feats, &fedl.tgt_feats),
        (&source.backbone, &source.dense_neighbors),
        (&target.backbone, &target.dense_neighbors),
        samples,
    )
    .context("RKDL matching failed")
}

mod superpoint_budget;
pub use superpoint_budget::apply_superpoint_budget;

#[cfg(test)]
mod tests;
