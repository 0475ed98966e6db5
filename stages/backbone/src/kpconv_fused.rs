//! The fused inference kernel of KPConv: neighbour gather + kernel-point correlation in
//! one pass over each query's neighbours, parallel over queries with rayon.
//!
//! The generic candle path materialises `[m, h, c]` gathered features and the
//! `[m, h, K]` influences; this kernel reads each neighbour's feature row once and
//! accumulates `w_jm * f_j` straight into the `[m, K*c]` output row. Each row is
//! computed by one task in a fixed order, so the result does not depend on the thread
//! count. No gradient flows through it.

use candle_core::{DType, Result, Storage, Tensor};
use d3former_common::geometry::pyramid::NeighborTable;
use rayon::prelude::*;

/// Runs `f` on the contiguous f32 CPU data of `t`.
pub fn with_f32_slice<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> Result<R> {
    let t = t.to_dtype(DType::F32)?.contiguous()?;
    let (storage, layout) = t.storage_and_layout();
    let Storage::Cpu(cpu) = &*storage else {
        candle_core::bail!("the fused KPConv kernel runs on the CPU only");
    };
    let data = cpu.as_slice::<f32>()?;
    let Some((start, end)) = layout.contiguous_offsets() else {
        candle_core::bail!("non-contiguous tensor in the fused KPConv kernel");
    };
    Ok(f(&data[start..end]))
}

/// Kernel-weighted neighbour sums and neighbour counts.
///
/// # Shapes
/// `s_feats: [n, c]`, `query: [m]`, `support: [n]`, `table: [m, k]` ->
/// (`[m, K*c]` with column `k*c + i` = `sum_j w_jk f_ji`, `[m]` counts of neighbours
/// with a positive feature sum, at least 1).
pub fn correlate(
    s_feats: &Tensor,
    query: &[[f32; 3]],
    support: &[[f32; 3]],
    table: &NeighborTable,
    kernel_points: &[[f32; 3]],
    sigma: f32,
) -> Result<(Tensor, Tensor)> {
    let (n, c) = s_feats.dims2()?;
    let m = table.num_queries;
    if n != support.len() || table.num_support != n || query.len() != m {
        candle_core::bail!("fused KPConv: {n} feature rows, {} support points, table {m} x {} over {}",
            support.len(), table.k, table.num_support);
    }
    let kk = kernel_points.len();
    let row_len = kk * c;
    let mut out = vec![0f32; m * row_len];
    let mut counts = vec![1f32; m];
    let inv_sigma = 1.0 / sigma;
    with_f32_slice(s_feats, |feats| {
        out.par_chunks_mut(row_len.max(1))
            .zip(counts.par_iter_mut())
            .enumerate()
            .with_min_len(16)
            .for_each(|(qi, (row, count))| {
                let q = query[qi];
                let mut num = 0u32;
                for &j in table.row(qi) {
                    let j = j as usize;
                    if j >= n {
                        continue; // shadow: zero features, zero influence
                    }
                    let f = &feats[j * c..(j + 1) * c];
                    if f.iter().sum::<f32>() > 0.0 {
                        num += 1;
                    }
                    let p = support[j];
                    let rel = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
                    for (k, kp) in kernel_points.iter().enumerate() {
                        let d = [rel[0] - kp[0], rel[1] - kp[1], rel[2] - kp[2]];
                        let w = 1.0 - (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() * inv_sigma;
                        if w > 0.0 {
                            let acc = &mut row[k * c..(k + 1) * c];
                            for (a, x) in acc.iter_mut().zip(f) {
                                *a += w * x;
                            }
                        }
                    }
                }
                *count = num.max(1) as f32;
            });
    })?;
    let device = s_feats.device();
    Ok((Tensor::from_vec(out, (m, row_len), device)?, Tensor::from_vec(counts, m, device)?))
}
