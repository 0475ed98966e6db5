//! Pooling and upsampling over neighbour tables (GeoTransformer's `maxpool`,
//! `nearest_upsample`), all differentiable candle ops.

use candle_core::{Result, Tensor};

use crate::pyramid_tensors::NeighborIndex;

/// LeakyReLU slope used throughout the backbone.
pub const LEAKY_SLOPE: f64 = 0.1;

/// `max(x, 0.1 x)` (= LeakyReLU for a slope below 1), one op with its own backward
/// (the bits of candle's `maximum`, see `d3former_common::nn`).
pub fn leaky_relu(x: &Tensor) -> Result<Tensor> {
    d3former_common::nn::leaky_relu(x, LEAKY_SLOPE)
}

/// Appends a zero row (the shadow point's features).
///
/// # Shapes
/// `[n, c]` -> `[n + 1, c]`.
pub fn pad_zero_row(x: &Tensor) -> Result<Tensor> {
    let (_, c) = x.dims2()?;
    let zero = Tensor::zeros((1, c), x.dtype(), x.device())?;
    Tensor::cat(&[x, &zero], 0)
}

/// Max over each query's neighbours; the shadow contributes a zero row, as in
/// GeoTransformer.
///
/// # Shapes
/// `x: [n, c]`, `neighbors: [m, k]` into `n` -> `[m, c]`.
pub fn maxpool(x: &Tensor, neighbors: &NeighborIndex) -> Result<Tensor> {
    let (_, c) = x.dims2()?;
    let (m, k) = (neighbors.num_queries(), neighbors.k());
    pad_zero_row(x)?
        .index_select(&neighbors.flat, 0)?
        .reshape((m, k, c))?
        .max(1)
}

/// Features of each query's nearest support point (first neighbour; zero if shadow).
///
/// # Shapes
/// `x: [n, c]`, `neighbors: [m, k]` into `n` -> `[m, c]`.
pub fn nearest_upsample(x: &Tensor, neighbors: &NeighborIndex) -> Result<Tensor> {
    pad_zero_row(x)?.index_select(&neighbors.first, 0)
}
