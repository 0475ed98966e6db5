//! FEDL: saliency-guided segmentation and the geometric transformer with
//! saliency-guided intra attention (docs/method.md §6-§8).
//!
//! ```text
//! backbone superpoints + feats ──► salient_masks ──► Fedl::forward ──► L2-normalised feats
//! ```

mod attention;
mod attention_op;
mod config;
mod embedding;
mod error;
pub mod flops;
mod geometry;
mod layer_norm_op;
mod layers;
mod lerp_table;
mod lookup_op;
mod sal;
mod scores_kernels;
mod segmentation;
mod simd;
mod transformer;

pub use attention::{Ffn, Norm, QkvProj};
pub use config::{AngleReduction, BlockKind, EmbeddingMode, FedlConfig};
pub use embedding::{sinusoidal, GeoEmbedding, LookupTables, TableSteps};
pub use error::FedlError;
pub use geometry::{forget_shared_indices, geo_indices, geo_indices_shared, GeoIndices};
pub use layers::{CrossLayer, GeoSelfLayer, Position};
pub use lookup_op::{GeoLookup, GeoScores};
pub use sal::SalLayer;
pub use segmentation::{salient_masks, Segmentation};
pub use transformer::{l2_normalize, Fedl, FedlInput};
