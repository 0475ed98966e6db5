//! Pooling and upsampling over neighbour tables (GeoTransformer's `maxpool`,
//! `nearest_upsample`), all differentiable (the max-pool as a custom op with its own
//! backward).

use std::sync::Arc;

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};
use d3former_common::candle_ops::{contiguous_f32, pool_chunks_mut};
use d3former_common::geometry::NeighborTable;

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
/// GeoTransformer. One op ([`MaxPool`]): the bits of [`maxpool_composed`] forward and
/// backward, without its `[m, k, c]` gather and candle's one-thread strided reduction.
///
/// # Shapes
/// `x: [n, c]`, `neighbors: [m, k]` into `n` -> `[m, c]`.
pub fn maxpool(x: &Tensor, neighbors: &NeighborIndex) -> Result<Tensor> {
    x.contiguous()?.apply_op1(MaxPool {
        table: neighbors.table.clone(),
    })
}

/// [`maxpool`] as candle ops: pad, gather `[m, k, c]`, `max` over `k` (the reference).
#[cfg(test)]
pub fn maxpool_composed(x: &Tensor, neighbors: &NeighborIndex) -> Result<Tensor> {
    let (_, c) = x.dims2()?;
    let (m, k) = (neighbors.num_queries(), neighbors.k());
    pad_zero_row(x)?
        .index_select(&neighbors.flat, 0)?
        .reshape((m, k, c))?
        .max(1)
}

/// Rows per task of [`MaxPool`]'s loops (fixed: every row is one task's alone, so the
/// bits do not depend on the thread count).
const ROWS_PER_TASK: usize = 32;

/// The max-pool op. Forward, per query and channel: start at the first neighbour's value
/// (0 for the shadow) and take a later neighbour's when the running value is less than
/// it, as candle's `max` does. Backward as candle's autograd of the composition: every
/// neighbour whose value equals the maximum (`==`, so ties and signed zeros as there)
/// gets the gradient, added into its row in the order of the table's entries (the order
/// of `index_select`'s backward); the shadow's share is dropped.
#[derive(Clone, Debug)]
struct MaxPool {
    table: Arc<NeighborTable>,
}

impl MaxPool {
    fn check(&self, n: usize) -> Result<()> {
        let t = &self.table;
        if t.num_support != n || t.indices.len() != t.num_queries * t.k || t.k == 0 {
            candle_core::bail!(
                "maxpool: {n} feature rows for a {} x {} table over {} points",
                t.num_queries,
                t.k,
                t.num_support
            );
        }
        Ok(())
    }
}

impl CustomOp1 for MaxPool {
    fn name(&self) -> &'static str {
        "maxpool"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let (n, c) = l.shape().dims2()?;
        self.check(n)?;
        let x = contiguous_f32(s, l, "maxpool", &"x")?;
        let t = &self.table;
        let value = |j: u32, ch: usize| {
            if (j as usize) < n {
                x[j as usize * c + ch]
            } else {
                0.0
            }
        };
        let mut out = vec![0f32; t.num_queries * c];
        pool_chunks_mut(&mut out, c.max(1) * ROWS_PER_TASK, |task, rows| {
            for (i, row) in rows.chunks_mut(c.max(1)).enumerate() {
                let nbrs = t.row(task * ROWS_PER_TASK + i);
                for (ch, o) in row.iter_mut().enumerate() {
                    let mut v = value(nbrs[0], ch);
                    for &j in &nbrs[1..] {
                        let s = value(j, ch);
                        if v < s {
                            v = s;
                        }
                    }
                    *o = v;
                }
            }
        });
        Ok((CpuStorage::F32(out), Shape::from((t.num_queries, c))))
    }

    fn bwd(&self, arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let (n, c) = arg.dims2()?;
        let t = &self.table;
        let (start, entries) = t.entries_by_support();
        let (x, y, g) = (
            arg.contiguous()?.flatten_all()?.to_vec1::<f32>()?,
            res.contiguous()?.flatten_all()?.to_vec1::<f32>()?,
            grad_res.contiguous()?.flatten_all()?.to_vec1::<f32>()?,
        );
        let mut dx = vec![0f32; n * c];
        pool_chunks_mut(&mut dx, c.max(1) * ROWS_PER_TASK, |task, rows| {
            for (i, row) in rows.chunks_mut(c.max(1)).enumerate() {
                let j = task * ROWS_PER_TASK + i;
                let xj = &x[j * c..(j + 1) * c];
                for &e in &entries[start[j]..start[j + 1]] {
                    let q = e as usize / t.k;
                    let (yq, gq) = (&y[q * c..(q + 1) * c], &g[q * c..(q + 1) * c]);
                    for ch in 0..c {
                        // candle adds `(x == y) * g`: `0 * g` where not equal, which leaves
                        // any sum that started at +0 unchanged.
                        if xj[ch] == yq[ch] {
                            row[ch] += gq[ch];
                        }
                    }
                }
            }
        });
        Ok(Some(Tensor::from_vec(dx, (n, c), arg.device())?))
    }
}

/// Features of each query's nearest support point (first neighbour; zero if shadow).
///
/// # Shapes
/// `x: [n, c]`, `neighbors: [m, k]` into `n` -> `[m, c]`.
pub fn nearest_upsample(x: &Tensor, neighbors: &NeighborIndex) -> Result<Tensor> {
    pad_zero_row(x)?.index_select(&neighbors.first, 0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};
    use d3former_common::candle_ops::check::bits;

    /// Features with ties (values repeated across neighbours), zeros of both signs,
    /// negative rows (so the shadow's 0 wins) and a table with shadows and a repeated
    /// neighbour.
    fn case() -> (Vec<f32>, NeighborTable, usize) {
        let (n, c) = (40, 6);
        let x: Vec<f32> = (0..n * c)
            .map(|i| match i % 11 {
                0 => 0.0,
                1 => -0.0,
                2 => 0.5,
                _ => ((i * 37 % 23) as f32 - 15.0) / 4.0,
            })
            .collect();
        let (m, k) = (25, 7);
        let indices: Vec<u32> = (0..m * k)
            .map(|e| match e % 9 {
                8 => n as u32, // shadow
                _ => ((e * 13 + e / k) % n) as u32,
            })
            .collect();
        let mut indices = indices;
        indices[3] = indices[2]; // the same neighbour twice in one row
        (
            x,
            NeighborTable {
                indices,
                num_queries: m,
                k,
                num_support: n,
            },
            c,
        )
    }

    #[test]
    fn the_maxpool_op_gives_the_bits_of_the_composition_forward_and_backward() {
        let (x, table, c) = case();
        let n = table.num_support;
        let dev = Device::Cpu;
        let index = NeighborIndex::new(&table, &dev).unwrap();
        let g: Vec<f32> = (0..table.num_queries * c)
            .map(|i| ((i * 7 % 13) as f32 - 6.0) / 3.0)
            .collect();
        let g = Tensor::from_vec(g, (table.num_queries, c), &dev).unwrap();
        let mut out = Vec::new();
        for op in [maxpool, maxpool_composed] {
            let v = Var::from_tensor(&Tensor::from_vec(x.clone(), (n, c), &dev).unwrap()).unwrap();
            let y = op(v.as_tensor(), &index).unwrap();
            let grads = (&y * &g).unwrap().sum_all().unwrap().backward().unwrap();
            out.push((bits(&y), bits(grads.get(v.as_tensor()).unwrap())));
        }
        assert_eq!(out[0].0, out[1].0, "forward");
        assert_eq!(out[0].1, out[1].1, "backward");
        // The case has ties: some row gets gradient from more than one query, and the
        // shadow wins somewhere (a zero maximum).
        let y = maxpool(&Tensor::from_vec(x, (n, c), &dev).unwrap(), &index).unwrap();
        let y = y.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert!(y.contains(&0.0) && y.iter().any(|&v| v > 0.0));
    }
}
