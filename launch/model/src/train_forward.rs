//! The model's training forward, in two halves around the ground truth (GeoTransformer's
//! training branch): [`Model::forward_coarse`] runs the backbone (the differentiable fused
//! KPConv), the saliency segmentation, FEDL (the position-score kernel with its backward)
//! and the patch partitions; the trainer then finds the GT superpoint pairs and picks those
//! that supervise the fine stage, and [`Model::forward_fine`] runs RKDL's training forward
//! on them. The losses live in the train crate; inference is [`Model::prepare`] +
//! [`Model::infer`].

use anyhow::{Context, Result};
use candle_core::{Device, Tensor};
use d3former_backbone::{BackboneOutput, KpConvFpn, KpConvPath, PyramidTensors};
use d3former_common::geometry::{build_pyramid, limit_points, voxel_downsample, Pyramid};
use d3former_common::{profile, PointCloud};
use d3former_fedl::EmbeddingMode;
use d3former_rkdl::{point_to_node_partition, PatchAssignment, PatchSide, Patches, RkdlOutput};

use crate::learned::{describe_learned, fedl_input, match_learned, segment_pair, LearnedCloud};
use crate::Model;

/// Where the saliency segmentation of FEDL's intra attention comes from in training.
#[derive(Clone, Copy)]
pub enum Segmenter<'a> {
    /// FEDL attention off (models [A]/[C]): no segmentation.
    Off,
    /// A frozen (pretrained baseline) backbone, as D3Former's recipe.
    Frozen(&'a KpConvFpn),
    /// The trained model's own backbone (its values only: the masks carry no gradient),
    /// as `register` / `eval` segment. Needed once the backbone learns rotations: a frozen
    /// rotation-naive backbone segments a turned cloud differently from an upright one.
    Own,
}

/// One training cloud ready for the backbone.
pub struct PreparedCloud {
    pub pyramid: Pyramid,
    pub tensors: PyramidTensors,
}

/// What the coarse half of the training forward produced for one pair (target first, as
/// the losses index it).
pub struct CoarseForward {
    pub target: BackboneOutput,
    pub source: BackboneOutput,
    /// FEDL's L2-normalised superpoint features, `[m, c]` / `[n, c]`, with the graph.
    pub target_feats: Tensor,
    pub source_feats: Tensor,
    /// Each superpoint's patch of `num_points_in_patch` dense points.
    pub target_patches: Patches,
    pub source_patches: Patches,
    /// Wall time of `backbone` and `fedl` (ms).
    pub forward_ms: Vec<(&'static str, f64)>,
}

impl Model {
    /// Inference, per cloud: preprocessing (voxel grid, the seeded point limit), pyramid,
    /// backbone and the superpoint budget (`max_superpoints`, else the preset's).
    pub fn prepare(
        &self,
        cloud: &PointCloud,
        max_superpoints: Option<usize>,
    ) -> Result<LearnedCloud> {
        describe_learned(self, cloud, max_superpoints)
    }

    /// Inference, per pair: FEDL then RKDL with the Table 1 plan of `samples`.
    pub fn infer(
        &self,
        source: &LearnedCloud,
        target: &LearnedCloud,
        samples: usize,
    ) -> Result<RkdlOutput> {
        match_learned(self, source, target, samples)
    }

    /// Training, per cloud: the voxel grid at the preset's size, the point limit with the
    /// sample's `seed` (the same subsample function as inference), the pyramid.
    pub fn prepare_training(&self, points: &[[f32; 3]], seed: u64) -> Result<PreparedCloud> {
        let p = self.cfg.pyramid();
        let mut pts = voxel_downsample(points, p.init_voxel_size)
            .context("voxelising a training cloud")?
            .points;
        if let Some(limit) = self.cfg.point_limit {
            pts = limit_points(pts, limit, seed);
        }
        let pyramid = build_pyramid(&pts, p).context("building the pyramid of a training cloud")?;
        let tensors = PyramidTensors::new(&pyramid, &Device::Cpu)?;
        Ok(PreparedCloud { pyramid, tensors })
    }

    /// Training, per pair, up to the GT: backbone, segmentation by `seg`, FEDL and the
    /// patch partitions, every tensor with its graph.
    pub fn forward_coarse(
        &self,
        target: &PreparedCloud,
        source: &PreparedCloud,
        seg: Segmenter<'_>,
    ) -> Result<CoarseForward> {
        let mut forward_ms = Vec::with_capacity(2);
        let mut clock = std::time::Instant::now();
        let mut lap = |name: &'static str| {
            forward_ms.push((name, clock.elapsed().as_secs_f64() * 1e3));
            clock = std::time::Instant::now();
        };
        // The fused KPConv kernel is differentiable (its own backward) and much faster
        // than the generic gather path.
        let span = profile::span("backbone");
        let bt = self
            .backbone
            .forward_with(&target.tensors, KpConvPath::Fused)?;
        let bs = self
            .backbone
            .forward_with(&source.tensors, KpConvPath::Fused)?;
        drop(span);
        lap("backbone");
        let fedl_span = profile::span("fedl");
        let fraction = self.cfg.fedl.salient_fraction;
        let (sal_t, sal_s) = match seg {
            Segmenter::Off => (
                vec![false; bt.superpoints.len()],
                vec![false; bs.superpoints.len()],
            ),
            Segmenter::Frozen(bb) => {
                let ft = bb.forward_inference(&target.tensors)?;
                let fs = bb.forward_inference(&source.tensors)?;
                let s = segment_pair(&fs, &ft, fraction)?;
                (s.tgt_salient, s.src_salient)
            }
            Segmenter::Own => {
                let s = segment_pair(&bs, &bt, fraction)?;
                (s.tgt_salient, s.src_salient)
            }
        };
        let (f_s, f_t) = self.fedl.forward_mode(
            fedl_input(&bs, &sal_s),
            fedl_input(&bt, &sal_t),
            EmbeddingMode::Lookup,
        )?;
        drop(fedl_span);
        lap("fedl");
        let k = self.cfg.rkdl.num_points_in_patch;
        let target_patches = point_to_node_partition(&bt.superpoints, &bt.dense_points, k)?;
        let source_patches = point_to_node_partition(&bs.superpoints, &bs.dense_points, k)?;
        Ok(CoarseForward {
            target: bt,
            source: bs,
            target_feats: f_t,
            source_feats: f_s,
            target_patches,
            source_patches,
            forward_ms,
        })
    }

    /// Training, per pair, after the GT: RKDL's training forward (Sinkhorn with its graph)
    /// on the superpoint pairs `(target, source)` that supervise the fine stage.
    pub fn forward_fine(
        &self,
        coarse: &CoarseForward,
        target_nodes: &[u32],
        source_nodes: &[u32],
    ) -> Result<PatchAssignment> {
        let _span = profile::span("rkdl");
        let side_t = PatchSide {
            dense_feats: &coarse.target.dense_feats,
            patches: &coarse.target_patches,
            nodes: target_nodes,
        };
        let side_s = PatchSide {
            dense_feats: &coarse.source.dense_feats,
            patches: &coarse.source_patches,
            nodes: source_nodes,
        };
        Ok(self.rkdl.forward_train(&side_t, &side_s)?)
    }
}
