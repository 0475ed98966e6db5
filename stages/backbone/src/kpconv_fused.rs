//! The fused KPConv kernel: neighbour gather + kernel-point correlation in one pass over
//! each query's neighbours, as a candle `CustomOp1` with its own backward, parallel on
//! candle's thread pool (`common::candle_ops::pool_chunks_mut`).
//!
//! The generic candle path materialises `[m, h, c]` gathered features and `[m, h, K]`
//! influences; this kernel reads each neighbour's feature row once and accumulates
//! `w_jk * f_j` straight into the `[m, K*c]` output row. The backward walks the
//! transposed table (support point -> queries, in query order) so every gradient row is
//! owned by one task: results do not depend on the thread count. No `scatter_add`.

use std::sync::Arc;

use candle_core::{CpuStorage, CustomOp1, DType, Layout, Result, Shape, Storage, Tensor};
use d3former_common::candle_ops::pool_chunks_mut;
use d3former_common::geometry::NeighborTable;
use d3former_common::geometry::{to_cylinder, to_frame, LocalFrame};

/// Rows per task of the parallel loops.
const ROWS_PER_TASK: usize = 16;

/// Runs `f` on the contiguous f32 CPU data of `t`.
pub fn with_f32_slice<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> Result<R> {
    let t = t.to_dtype(DType::F32)?.contiguous()?;
    let (storage, layout) = t.storage_and_layout();
    let Storage::Cpu(cpu) = &*storage else {
        candle_core::bail!("the fused KPConv kernel runs on the CPU only");
    };
    slice_of(cpu, layout).map(f)
}

fn slice_of<'a>(cpu: &'a CpuStorage, layout: &Layout) -> Result<&'a [f32]> {
    let data = cpu.as_slice::<f32>()?;
    match layout.contiguous_offsets() {
        Some((start, end)) => Ok(&data[start..end]),
        None => candle_core::bail!("non-contiguous tensor in the fused KPConv kernel"),
    }
}

/// The geometry of one KPConv call (owned: the op lives in the autograd graph).
#[derive(Clone, Debug)]
pub struct Correlate {
    pub query: Arc<Vec<[f32; 3]>>,
    pub support: Arc<Vec<[f32; 3]>>,
    pub table: Arc<NeighborTable>,
    pub kernel_points: Vec<[f32; 3]>,
    pub sigma: f32,
    /// Per-query local frames (`BackboneConfig::kernel_frame = local | cylindrical`): the
    /// neighbour offsets are expressed in them before the kernel points are met.
    pub frames: Option<Arc<KernelFrames>>,
}

/// The local frame of every query of one neighbour table, and how an offset meets it.
#[derive(Clone, Debug)]
pub struct KernelFrames {
    pub frames: Vec<LocalFrame>,
    /// Cylindrical coordinates about the frame's normal ([`to_cylinder`]) instead of the
    /// whole frame ([`to_frame`]).
    pub cylindrical: bool,
}

impl KernelFrames {
    /// The offset `d` of a neighbour of query `q` as the kernel points see it.
    #[inline]
    pub fn offset(&self, q: usize, d: [f32; 3]) -> [f32; 3] {
        match self.cylindrical {
            true => to_cylinder(&self.frames[q], d),
            false => to_frame(&self.frames[q], d),
        }
    }

    /// Number of queries (one frame each).
    pub fn len(&self) -> usize {
        self.frames.len()
    }
}

impl Correlate {
    /// Influences of support point `j` on the kernel points of query `q`.
    #[inline]
    fn influences(&self, q: usize, j: usize, w: &mut [f32]) {
        let (p, qp) = (self.support[j], self.query[q]);
        let mut rel = [p[0] - qp[0], p[1] - qp[1], p[2] - qp[2]];
        if let Some(frames) = &self.frames {
            rel = frames.offset(q, rel);
        }
        let inv_sigma = 1.0 / self.sigma;
        for (wk, kp) in w.iter_mut().zip(&self.kernel_points) {
            let d = [rel[0] - kp[0], rel[1] - kp[1], rel[2] - kp[2]];
            *wk = 1.0 - (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() * inv_sigma;
        }
    }

    fn check(&self, n: usize) -> Result<()> {
        let t = &self.table;
        if let Some(f) = &self.frames {
            if f.len() != t.num_queries {
                candle_core::bail!(
                    "fused KPConv: {} local frames for {} queries",
                    f.len(),
                    t.num_queries
                );
            }
        }
        if n != self.support.len() || t.num_support != n || self.query.len() != t.num_queries {
            candle_core::bail!(
                "fused KPConv: {n} feature rows, {} support points, table {} x {} over {}",
                self.support.len(),
                t.num_queries,
                t.k,
                t.num_support
            );
        }
        Ok(())
    }

    /// # Shapes
    /// `feats: [n, c]` -> `[m, K*c]`, column `k*c + i` = `sum_j w_jk f_ji`.
    fn forward_rows(&self, feats: &[f32], c: usize) -> Vec<f32> {
        let (n, kk) = (self.support.len(), self.kernel_points.len());
        let row_len = kk * c;
        let mut out = vec![0f32; self.table.num_queries * row_len];
        pool_chunks_mut(&mut out, row_len.max(1) * ROWS_PER_TASK, |t, rows| {
            let mut w = vec![0f32; kk];
            for (i, row) in rows.chunks_mut(row_len.max(1)).enumerate() {
                let q = t * ROWS_PER_TASK + i;
                for &j in self.table.row(q) {
                    let j = j as usize;
                    if j >= n {
                        continue; // shadow: zero features, zero influence
                    }
                    self.influences(q, j, &mut w);
                    let f = &feats[j * c..(j + 1) * c];
                    for (k, &wk) in w.iter().enumerate() {
                        if wk > 0.0 {
                            for (a, x) in row[k * c..(k + 1) * c].iter_mut().zip(f) {
                                *a += wk * x;
                            }
                        }
                    }
                }
            }
        });
        out
    }

    /// # Shapes
    /// `grad: [m, K*c]` -> `[n, c]`.
    fn backward_rows(&self, grad: &[f32], c: usize) -> Vec<f32> {
        let (n, kk) = (self.support.len(), self.kernel_points.len());
        // For every support point, the entries that name it, in ascending query order.
        let (start, entries) = self.table.entries_by_support();
        let k = self.table.k;
        let mut out = vec![0f32; n * c];
        pool_chunks_mut(&mut out, c.max(1) * ROWS_PER_TASK, |t, rows| {
            let mut w = vec![0f32; kk];
            for (i, row) in rows.chunks_mut(c.max(1)).enumerate() {
                let j = t * ROWS_PER_TASK + i;
                for &e in &entries[start[j]..start[j + 1]] {
                    let q = e as usize / k;
                    self.influences(q, j, &mut w);
                    let g = &grad[q * kk * c..(q + 1) * kk * c];
                    for (k, &wk) in w.iter().enumerate() {
                        if wk > 0.0 {
                            for (a, x) in row.iter_mut().zip(&g[k * c..(k + 1) * c]) {
                                *a += wk * x;
                            }
                        }
                    }
                }
            }
        });
        out
    }
}

impl CustomOp1 for Correlate {
    fn name(&self) -> &'static str {
        "kpconv-correlate"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let (n, c) = layout.shape().dims2()?;
        self.check(n)?;
        let out = self.forward_rows(slice_of(storage, layout)?, c);
        Ok((
            CpuStorage::F32(out),
            Shape::from((self.table.num_queries, self.kernel_points.len() * c)),
        ))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let _span = d3former_common::profile::span("backward.kpconv");
        let (n, c) = arg.dims2()?;
        let g = with_f32_slice(grad_res, |g| self.backward_rows(g, c))?;
        Ok(Some(Tensor::from_vec(g, (n, c), arg.device())?))
    }
}

/// Neighbour counts as GeoTransformer normalises: neighbours with a positive feature
/// sum, at least 1 (the shadow has zero features and never counts).
///
/// # Shapes
/// `s_feats: [n, c]`, `table: [m, k]` -> `[m]`.
pub fn neighbor_counts(s_feats: &Tensor, table: &NeighborTable) -> Result<Tensor> {
    let (n, c) = s_feats.dims2()?;
    let positive: Vec<bool> = with_f32_slice(s_feats, |f| {
        f.chunks(c.max(1))
            .map(|r| r.iter().sum::<f32>() > 0.0)
            .collect()
    })?;
    let counts: Vec<f32> = (0..table.num_queries)
        .map(|q| {
            table
                .row(q)
                .iter()
                .filter(|&&j| (j as usize) < n && positive[j as usize])
                .count()
                .max(1) as f32
        })
        .collect();
    Tensor::from_vec(counts, table.num_queries, s_feats.device())
}

/// Kernel-weighted neighbour sums (differentiable w.r.t. `s_feats` through the op's
/// backward) and neighbour counts.
///
/// # Shapes
/// `s_feats: [n, c]` -> (`[m, K*c]`, `[m]`).
pub fn correlate(s_feats: &Tensor, op: Correlate) -> Result<(Tensor, Tensor)> {
    let s_feats = s_feats.to_dtype(DType::F32)?.contiguous()?;
    let count = neighbor_counts(&s_feats, &op.table)?;
    Ok((s_feats.apply_op1(op)?, count))
}
