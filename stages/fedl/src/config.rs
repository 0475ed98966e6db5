//! FEDL configuration (docs/method.md §7-§8).

use serde::{Deserialize, Serialize};

/// How the geometric structure embedding is evaluated.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EmbeddingMode {
    /// Inference: interpolation tables of `W_D emb(rho)` and `W_A emb(theta)`
    /// (error bounded by `table_tolerance`), fused with the attention scores by
    /// `lookup_op::GeoScores` run without its backward; never builds `[N, N, k, d]`.
    #[default]
    Tabulated,
    /// Reference: the direct formula with candle ops (differentiable, `O(N^2 k d^2)`
    /// work and `[N, N, k, d]` memory).
    Direct,
    /// Training: the same tables and kernel with the graph kept (steps at least 1/256),
    /// `O(H N^2)` memory, within `table_tolerance` of `Direct`.
    Lookup,
}

/// How the `k` angle embeddings of a pair are reduced.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AngleReduction {
    #[default]
    Max,
    Mean,
}

/// One transformer block kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BlockKind {
    /// Geometric self-attention (GeoTransformer's `RPETransformerLayer`).
    #[serde(rename = "self")]
    SelfAttn,
    /// Saliency-guided intra attention (FEDL: non-salient queries salient).
    Sal,
    /// Cross attention (target updated first, then source from the updated target).
    Cross,
}

/// FEDL transformer configuration. Defaults are the `3dmatch` preset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FedlConfig {
    /// Superpoint feature width from the backbone (1024 3DMatch, 2048 KITTI).
    pub input_dim: usize,
    /// Attention width d (256 3DMatch, 128 KITTI).
    pub hidden_dim: usize,
    /// Output width after `out_proj` (256).
    pub output_dim: usize,
    /// Attention heads H (4).
    pub num_heads: usize,
    /// Block sequence; default `self, sal, cross` x 3. `sal` blocks are skipped
    /// when `fedl_attention` is false.
    pub blocks: Vec<BlockKind>,
    /// Distance embedding scale in metres (0.2 3DMatch, 4.8 KITTI).
    pub sigma_d: f32,
    /// Angle embedding scale in degrees (15).
    pub sigma_a_deg: f32,
    /// Nearest superpoints used for the angle embedding (3).
    pub angle_k: usize,
    pub reduction_a: AngleReduction,
    /// Fraction of each cloud's superpoints that are salient (0.35).
    pub salient_fraction: f32,
    /// The FEDL saliency-guided intra attention; off gives GeoTransformer's
    /// transformer (the paper's models [A] / [C]).
    pub fedl_attention: bool,
    /// Largest interpolation error of the inference tables per embedding
    /// component (2.5e-5; the step follows from the weights, at most 0.05).
    pub table_tolerance: f32,
    /// LayerNorm epsilon (PyTorch's 1e-5).
    pub layer_norm_eps: f64,
}

/// GeoTransformer's 3DMatch numbers (`configs/3dmatch.toml` writes the same); the named
/// presets are the model config TOMLs in `configs/`.
impl Default for FedlConfig {
    fn default() -> Self {
        Self {
            input_dim: 1024,
            hidden_dim: 256,
            output_dim: 256,
            num_heads: 4,
            blocks: Self::default_blocks(),
            sigma_d: 0.2,
            sigma_a_deg: 15.0,
            angle_k: 3,
            reduction_a: AngleReduction::Max,
            salient_fraction: 0.35,
            fedl_attention: true,
            table_tolerance: 2.5e-5,
            layer_norm_eps: 1e-5,
        }
    }
}

impl FedlConfig {
    /// The default `self, sal, cross` x 3 block list.
    pub fn default_blocks() -> Vec<BlockKind> {
        [BlockKind::SelfAttn, BlockKind::Sal, BlockKind::Cross].repeat(3)
    }

    /// Checks the numbers that would otherwise fail deep inside a forward.
    pub fn validate(&self) -> Result<(), crate::FedlError> {
        let bad = |reason: String| Err(crate::FedlError::Config { reason });
        if self.num_heads == 0
            || self.hidden_dim == 0
            || !self.hidden_dim.is_multiple_of(self.num_heads)
        {
            return bad(format!(
                "hidden_dim {} must be a positive multiple of num_heads {}",
                self.hidden_dim, self.num_heads
            ));
        }
        if !self.hidden_dim.is_multiple_of(2) {
            return bad(format!(
                "hidden_dim {} must be even (sin/cos pairs)",
                self.hidden_dim
            ));
        }
        if self.input_dim == 0 || self.output_dim == 0 || self.angle_k == 0 {
            return bad("input_dim, output_dim and angle_k must be positive".into());
        }
        if !(self.sigma_d > 0.0 && self.sigma_a_deg > 0.0 && self.table_tolerance > 0.0) {
            return bad("sigma_d, sigma_a_deg and table_tolerance must be positive".into());
        }
        if !(0.0..=1.0).contains(&self.salient_fraction) {
            return bad(format!(
                "salient_fraction {} not in [0, 1]",
                self.salient_fraction
            ));
        }
        Ok(())
    }
}
