//! Rigid KPConv (Thomas et al. 2019) as GeoTransformer implements it.
//!
//! For query `q` with neighbours `x_j` (shadow neighbours padded at `SHADOW_COORD` with
//! zero features): influence `w_jm = max(0, 1 - |(x_j - q) - k_m| / sigma)`,
//! `out = (sum_m (sum_j w_jm f_j) W_m) / max(1, #{j : sum(f_j) > 0}) + b`.

use std::sync::Arc;

use candle_core::{DType, Result, Tensor, D};
use candle_nn::{Init, VarBuilder};

use crate::kernel_points::disposition;
use crate::kpconv_fused::{self, KernelFrames};
use crate::pyramid_tensors::{LevelTensors, NeighborIndex};

/// Where a KPConv layer runs: the queries' level, the support level (whose points carry
/// the input features), the neighbour table from queries into the support, and with the
/// local kernel frame each query's frame.
#[derive(Clone, Copy)]
pub struct Neighborhood<'a> {
    pub query: &'a LevelTensors,
    pub support: &'a LevelTensors,
    pub neighbors: &'a NeighborIndex,
    pub frames: Option<&'a Arc<KernelFrames>>,
}

/// Which implementation runs the gather + kernel correlation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KpConvPath {
    /// Differentiable candle ops (index_select, broadcast, batched matmul).
    Generic,
    /// Plain-Rust rayon kernel (a candle `CustomOp1` with its own backward); same
    /// values and gradients as `Generic` to float rounding, several times faster.
    Fused,
}

/// Weights: `<prefix>.weights [K, in, out]`, `<prefix>.bias [out]`; the buffer
/// `<prefix>.kernel_points [K, 3]` (not trainable) is read from `vb` when present,
/// otherwise the built-in disposition scaled by `radius`.
#[derive(Clone, Debug)]
pub struct KpConv {
    weights: Tensor,
    bias: Option<Tensor>,
    kernel_points: Tensor,
    kernel_points_v: Vec<[f32; 3]>,
    sigma: f64,
    in_dim: usize,
    out_dim: usize,
    prefix: String,
}

impl KpConv {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        vb: VarBuilder,
        in_dim: usize,
        out_dim: usize,
        kernel_size: usize,
        radius: f64,
        sigma: f64,
        bias: bool,
    ) -> Result<Self> {
        // PyTorch kaiming_uniform(a = sqrt 5) on [K, in, out]: fan_in = in * out.
        let bound = 1.0 / ((in_dim * out_dim) as f64).sqrt();
        let init = Init::Uniform {
            lo: -bound,
            up: bound,
        };
        let weights = vb.get_with_hints((kernel_size, in_dim, out_dim), "weights", init)?;
        let bias = if bias {
            Some(vb.get_with_hints(out_dim, "bias", init)?)
        } else {
            None
        };
        let kernel_points = if vb.contains_tensor("kernel_points") {
            vb.get((kernel_size, 3), "kernel_points")?
                .to_dtype(DType::F32)?
                .detach()
        } else {
            let kp = disposition(kernel_size, radius)
                .map_err(|e| candle_core::Error::Msg(e.to_string()))?;
            Tensor::from_iter(kp.into_iter().flatten(), vb.device())?.reshape((kernel_size, 3))?
        };
        let kernel_points_v = kernel_points
            .to_vec2::<f32>()?
            .into_iter()
            .map(|r| [r[0], r[1], r[2]])
            .collect();
        let prefix = vb.prefix();
        Ok(Self {
            weights,
            bias,
            kernel_points,
            kernel_points_v,
            sigma,
            in_dim,
            out_dim,
            prefix,
        })
    }

    /// `(name, tensor)` of the non-trainable `kernel_points` buffer, for saving weights.
    pub fn kernel_points_buffer(&self) -> (String, Tensor) {
        let name = if self.prefix.is_empty() {
            "kernel_points".to_string()
        } else {
            format!("{}.kernel_points", self.prefix)
        };
        (name, self.kernel_points.clone())
    }

    pub fn kernel_size(&self) -> usize {
        self.kernel_points_v.len()
    }

    /// With `frames` (one per query), every neighbour offset is expressed in its query's
    /// local frame before it meets the kernel points (`KernelFrame::Local`).
    ///
    /// # Shapes
    /// `feats: [n, in]` on `support` (n points), queries `[m, 3]`, `neighbors: [m, k]`
    /// into `support`, `frames: [m]` -> `[m, out]`.
    pub fn forward(&self, feats: &Tensor, at: Neighborhood, path: KpConvPath) -> Result<Tensor> {
        let (_, c) = feats.dims2()?;
        if c != self.in_dim {
            candle_core::bail!(
                "KPConv {}: {c} input channels, expected {}",
                self.prefix,
                self.in_dim
            );
        }
        let kk = self.kernel_size();
        let (weighted, count) = match path {
            KpConvPath::Generic => self.correlate_generic(feats, at)?,
            KpConvPath::Fused => kpconv_fused::correlate(
                feats,
                kpconv_fused::Correlate {
                    query: at.query.points.clone(),
                    support: at.support.points.clone(),
                    table: at.neighbors.table.clone(),
                    kernel_points: self.kernel_points_v.clone(),
                    sigma: self.sigma as f32,
                    frames: at.frames.cloned(),
                },
            )?,
        };
        let w = self.weights.reshape((kk * c, self.out_dim))?; // [K*in, out]
        let out = weighted.matmul(&w)?.broadcast_div(&count.unsqueeze(1)?)?; // [m, out]
        match &self.bias {
            Some(b) => out.broadcast_add(b),
            None => Ok(out),
        }
    }

    /// Returns the kernel-weighted neighbour sums `[m, K*in]` and the neighbour
    /// counts `[m]` (at least 1), with candle ops only.
    fn correlate_generic(&self, feats: &Tensor, at: Neighborhood<'_>) -> Result<(Tensor, Tensor)> {
        let Neighborhood {
            query,
            support,
            neighbors,
            frames,
        } = at;
        let (m, h) = (neighbors.num_queries(), neighbors.k());
        let (n, c) = feats.dims2()?;
        let kk = self.kernel_size();
        let nbr = support
            .padded_points
            .index_select(&neighbors.flat, 0)?
            .reshape((m, h, 3))?;
        let mut rel = nbr.broadcast_sub(&query.points_t.unsqueeze(1)?)?; // [m, h, 3]
        if let Some(frames) = frames {
            if frames.len() != m {
                candle_core::bail!(
                    "KPConv {}: {} frames for {m} queries",
                    self.prefix,
                    frames.len()
                );
            }
            // Rows of each frame are its axes: offset_local = F d, i.e. rel @ F^T.
            let f = Tensor::from_iter(
                frames.frames.iter().flatten().flatten().copied(),
                rel.device(),
            )?
            .reshape((m, 3, 3))?;
            let local = rel.matmul(&f.transpose(1, 2)?.contiguous()?)?;
            rel = match frames.cylindrical {
                // [sqrt(|d|^2 - h^2), 0, h], h = the coordinate along the normal.
                true => {
                    let h = local.narrow(2, 2, 1)?;
                    let rho = (rel.sqr()?.sum_keepdim(2)? - h.sqr()?)?.relu()?.sqrt()?;
                    Tensor::cat(&[&rho, &h.zeros_like()?, &h], 2)?
                }
                false => local,
            };
        }
        let mut sq: Option<Tensor> = None;
        for d in 0..3 {
            let kd = self.kernel_points.narrow(1, d, 1)?.reshape((1, 1, kk))?;
            let diff = rel.narrow(2, d, 1)?.broadcast_sub(&kd)?.sqr()?; // [m, h, K]
            sq = Some(match sq {
                None => diff,
                Some(s) => (s + diff)?,
            });
        }
        let sq = sq.ok_or_else(|| candle_core::Error::Msg("no coordinates".into()))?;
        let influence = sq.sqrt()?.affine(-1.0 / self.sigma, 1.0)?.relu()?; // [m, h, K]
        let influence = influence.transpose(1, 2)?.contiguous()?; // [m, K, h]
        let zero = Tensor::zeros((1, c), feats.dtype(), feats.device())?;
        let padded = Tensor::cat(&[feats, &zero], 0)?; // [n + 1, c]
        debug_assert_eq!(padded.dim(0)?, n + 1);
        let nbr_feats = padded
            .index_select(&neighbors.flat, 0)?
            .reshape((m, h, c))?; // [m, h, c]
        let weighted = influence.matmul(&nbr_feats)?.reshape((m, kk * c))?; // [m, K*c]
        let count = nbr_feats
            .detach()
            .sum(D::Minus1)?
            .gt(0.0)?
            .to_dtype(DType::F32)?
            .sum(1)?
            .maximum(1.0)?; // [m]
        Ok((weighted, count))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pyramid_tensors::{LevelTensors, NeighborIndex, SHADOW_COORD};
    use candle_core::Device;
    use d3former_common::geometry::NeighborTable;
    use std::collections::HashMap;

    fn at<'a>(
        query: &'a LevelTensors,
        support: &'a LevelTensors,
        neighbors: &'a NeighborIndex,
    ) -> Neighborhood<'a> {
        Neighborhood {
            query,
            support,
            neighbors,
            frames: None,
        }
    }

    /// The neighbour table of one query: its `k` neighbours among `num_support` points
    /// (`num_support` is the shadow).
    fn one_query<const K: usize>(indices: [u32; K], num_support: usize) -> NeighborTable {
        NeighborTable {
            indices: indices.to_vec(),
            num_queries: 1,
            k: K,
            num_support,
        }
    }

    fn level(points: Vec<[f32; 3]>, table: NeighborTable) -> LevelTensors {
        let dev = Device::Cpu;
        let n = points.len();
        let mut flat: Vec<f32> = points.iter().flatten().copied().collect();
        flat.extend([SHADOW_COORD; 3]);
        let padded = Tensor::from_vec(flat, (n + 1, 3), &dev).unwrap();
        LevelTensors {
            points_t: padded.narrow(0, 0, n).unwrap(),
            padded_points: padded,
            neighbors: NeighborIndex::new(&table, &dev).unwrap(),
            points: std::sync::Arc::new(points),
        }
    }

    /// One kernel point at the origin, identity weights, sigma 1.
    fn one_point_kpconv(c: usize) -> KpConv {
        let dev = Device::Cpu;
        let eye = Tensor::eye(c, DType::F32, &dev)
            .unwrap()
            .reshape((1, c, c))
            .unwrap();
        let tensors = HashMap::from([
            ("weights".to_string(), eye),
            (
                "bias".to_string(),
                Tensor::zeros(c, DType::F32, &dev).unwrap(),
            ),
            (
                "kernel_points".to_string(),
                Tensor::zeros((1, 3), DType::F32, &dev).unwrap(),
            ),
        ]);
        let vb = VarBuilder::from_tensors(tensors, DType::F32, &dev);
        KpConv::new(vb, c, c, 1, 1.0, 1.0, true).unwrap()
    }

    #[test]
    fn one_kernel_point_identity_weights_is_a_weighted_neighbour_mean() {
        // Support: points at distance 0, 0.5 and 2 (outside sigma) from the query at the
        // origin, plus a point with a negative feature sum at distance 0.75.
        let support_pts = vec![
            [0.0, 0.0, 0.0],
            [0.5, 0.0, 0.0],
            [0.0, 2.0, 0.0],
            [0.0, 0.0, 0.75],
        ];
        let feats = Tensor::new(
            &[[1f32, 2.], [4., 6.], [100., 100.], [-8., 0.]],
            &Device::Cpu,
        )
        .unwrap();
        let full = one_query([0, 1, 2, 3, 4, 4], 4);
        let support = level(support_pts, full.clone());
        let query = level(vec![[0.0, 0.0, 0.0]], one_query([0], 1));
        let nbrs = NeighborIndex::new(&full, &Device::Cpu).unwrap();
        let conv = one_point_kpconv(2);
        // Influences 1, 0.5, 0, 0.25; three neighbours with a positive sum (the shadow
        // rows and the negative one do not count).
        let want = [
            (1.0 + 0.5 * 4.0 - 0.25 * 8.0) / 3.0,
            (2.0 + 0.5 * 6.0) / 3.0,
        ];
        for path in [KpConvPath::Generic, KpConvPath::Fused] {
            let out = conv
                .forward(&feats, at(&query, &support, &nbrs), path)
                .unwrap()
                .to_vec2::<f32>()
                .unwrap();
            for (a, b) in out[0].iter().zip(want.iter()) {
                assert!((a - b).abs() < 1e-6, "{path:?}: {a} vs {b}");
            }
        }
        // The shadow contributes nothing: dropping the padding gives the same output.
        let short = one_query([0, 1, 2, 3], 4);
        let nbrs_short = NeighborIndex::new(&short, &Device::Cpu).unwrap();
        let a = conv
            .forward(
                &feats,
                at(&query, &support, &nbrs_short),
                KpConvPath::Generic,
            )
            .unwrap();
        let b = conv
            .forward(&feats, at(&query, &support, &nbrs), KpConvPath::Generic)
            .unwrap();
        assert_eq!(a.to_vec2::<f32>().unwrap(), b.to_vec2::<f32>().unwrap());
    }

    #[test]
    fn all_shadow_neighbourhood_gives_the_bias() {
        let support = level(vec![[0.0, 0.0, 0.0]], one_query([0], 1));
        let table = one_query([1, 1], 1);
        let nbrs = NeighborIndex::new(&table, &Device::Cpu).unwrap();
        let feats = Tensor::new(&[[3f32, 5.]], &Device::Cpu).unwrap();
        let conv = one_point_kpconv(2);
        for path in [KpConvPath::Generic, KpConvPath::Fused] {
            let out = conv
                .forward(&feats, at(&support, &support, &nbrs), path)
                .unwrap();
            assert_eq!(out.to_vec2::<f32>().unwrap(), vec![vec![0.0, 0.0]]);
        }
    }
}
