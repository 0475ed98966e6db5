//! GroupNorm over `[n, c]` point features, optionally followed by LeakyReLU, as one
//! custom op with its own backward.
//!
//! The composition of candle ops (two column-sum matmuls, broadcasts, sqr, sqrt, div,
//! mul, add, then `maximum(x, 0.1 x)`) made candle's generic backward the largest part
//! of a training step: every broadcast's backward sums `[n, c]` over its rows (a strided
//! reduction that candle runs on one thread), and the LeakyReLU's backward compares and
//! selects. Per group `g` of `c / G` channels over all `n` points, with
//! `xh = (x - mean_g) / sqrt(var_g + eps)`, `y = xh w + b`, `z = y` or `LeakyReLU(y)`:
//!
//! ```text
//! dy  = dz (1 where y > 0, else the slope; 1 everywhere without the activation)
//! db  = sum_n dy,   dw = sum_n dy xh                      (per channel)
//! dx  = (dy w - sum_g(w db) / M - xh sum_g(w dw) / M) / sqrt(var_g + eps),  M = n c / G
//! ```
//!
//! Sums over the points run over fixed row chunks, combined in chunk order (f64), so
//! the result does not depend on the thread count. The parallel loops run on candle's
//! own CPU thread pool ([`pool_chunks_mut`]).

use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};
use d3former_common::candle_ops::{contiguous_f32, pool_chunks_mut};

/// Row chunks of the column sums (fixed: thread-count independent).
const CHUNKS: usize = 16;
/// Rows per task of the elementwise passes.
const ROWS_PER_TASK: usize = 256;

/// Per-channel sums of `f(row, channel, value)` over the rows of `x` (`[n, c]`), in f64.
fn column_sums(x: &[f32], c: usize, f: impl Fn(usize, usize, f32) -> f64 + Sync) -> Vec<f64> {
    let n = x.len() / c.max(1);
    let per = n.div_ceil(CHUNKS).max(1);
    let mut partial = vec![0.0f64; CHUNKS * c];
    pool_chunks_mut(&mut partial, c, |ch, s| {
        for r in (ch * per).min(n)..((ch + 1) * per).min(n) {
            for (j, (acc, &v)) in s.iter_mut().zip(&x[r * c..(r + 1) * c]).enumerate() {
                *acc += f(r, j, v);
            }
        }
    });
    let mut total = vec![0.0f64; c];
    for p in partial.chunks(c) {
        total.iter_mut().zip(p).for_each(|(t, v)| *t += v);
    }
    total
}

/// Per-channel sums -> per-group sums, broadcast back to each channel.
fn group_totals(s: &[f64], groups: usize) -> Vec<f64> {
    let cg = s.len() / groups;
    s.chunks(cg)
        .flat_map(|g| {
            let t: f64 = g.iter().sum();
            std::iter::repeat_n(t, cg)
        })
        .collect()
}

#[derive(Clone, Copy, Debug)]
struct GroupNormOp {
    groups: usize,
    eps: f64,
    /// LeakyReLU's negative slope, or none.
    slope: Option<f32>,
}

/// Per channel: the group's mean and `1 / sqrt(var + eps)` (biased variance, two-pass),
/// and the number of values in a group.
struct Stats {
    mean: Vec<f32>,
    rstd: Vec<f32>,
    count: f64,
}

impl Stats {
    /// `y = x a + a0` per channel: the normalisation and the affine map in one.
    fn affine(&self, w: &[f32], b: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let a: Vec<f32> = self.rstd.iter().zip(w).map(|(r, w)| r * w).collect();
        let a0 = (0..a.len()).map(|j| b[j] - self.mean[j] * a[j]).collect();
        (a, a0)
    }
}

/// The activation's derivative at `y` (`slope` 1 without one), as a select (no branch).
#[inline(always)]
fn gain(y: f32, slope: f32) -> f32 {
    if y > 0.0 {
        1.0
    } else {
        slope
    }
}

impl GroupNormOp {
    fn stats(&self, x: &[f32], c: usize) -> Stats {
        let n = x.len() / c;
        let count = (n * (c / self.groups)).max(1) as f64;
        let mean: Vec<f64> = group_totals(&column_sums(x, c, |_, _, v| v as f64), self.groups)
            .into_iter()
            .map(|s| s / count)
            .collect();
        let var = group_totals(
            &column_sums(x, c, |_, j, v| {
                let d = v as f64 - mean[j];
                d * d
            }),
            self.groups,
        );
        Stats {
            rstd: var
                .iter()
                .map(|v| (1.0 / (v / count + self.eps).sqrt()) as f32)
                .collect(),
            mean: mean.into_iter().map(|m| m as f32).collect(),
            count,
        }
    }

    fn check(&self, x: &Layout, w: &Layout, b: &Layout) -> Result<(usize, usize)> {
        let (n, c) = x.shape().dims2()?;
        if w.shape().elem_count() != c
            || b.shape().elem_count() != c
            || self.groups == 0
            || !c.is_multiple_of(self.groups)
        {
            candle_core::bail!(
                "group-norm: input {:?}, weight {:?}, bias {:?}, {} groups",
                x.shape().dims(),
                w.shape().dims(),
                b.shape().dims(),
                self.groups
            );
        }
        Ok((n, c))
    }
}

impl CustomOp3 for GroupNormOp {
    fn name(&self) -> &'static str {
        "group-norm"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (_, c) = self.check(l1, l2, l3)?;
        let x = contiguous_f32(s1, l1, "group-norm", &"input")?;
        let w = contiguous_f32(s2, l2, "group-norm", &"weight")?;
        let b = contiguous_f32(s3, l3, "group-norm", &"bias")?;
        let st = self.stats(x, c);
        let (a, a0) = st.affine(w, b);
        let slope = self.slope.unwrap_or(1.0);
        let mut out = vec![0.0f32; x.len()];
        pool_chunks_mut(&mut out, c * ROWS_PER_TASK, |k, oc| {
            let xc = &x[k * c * ROWS_PER_TASK..][..oc.len()];
            for (o_row, x_row) in oc.chunks_mut(c).zip(xc.chunks(c)) {
                for (((o, &v), &a), &a0) in o_row.iter_mut().zip(x_row).zip(&a).zip(&a0) {
                    let y = v * a + a0;
                    *o = y * gain(y, slope);
                }
            }
        });
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let _span = d3former_common::profile::span("backward.group_norm");
        let (n, c) = x.dims2()?;
        let xs = x.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let ws = w.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let bs = b.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let gz = grad_res.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let st = self.stats(&xs, c);
        let xh = |r: usize, j: usize| (xs[r * c + j] - st.mean[j]) * st.rstd[j];
        // dz -> dy through the activation (y recomputed from x, as the forward has it).
        let dy: Vec<f32> = match self.slope {
            None => gz,
            Some(slope) => {
                let (a, a0) = st.affine(&ws, &bs);
                let mut dy = vec![0.0f32; n * c];
                pool_chunks_mut(&mut dy, c * ROWS_PER_TASK, |k, dc| {
                    let off = k * c * ROWS_PER_TASK;
                    let (xc, gc) = (&xs[off..][..dc.len()], &gz[off..][..dc.len()]);
                    for ((d_row, x_row), g_row) in
                        dc.chunks_mut(c).zip(xc.chunks(c)).zip(gc.chunks(c))
                    {
                        for ((((d, &v), &g), &a), &a0) in
                            d_row.iter_mut().zip(x_row).zip(g_row).zip(&a).zip(&a0)
                        {
                            *d = g * gain(v * a + a0, slope);
                        }
                    }
                });
                dy
            }
        };
        let db = column_sums(&dy, c, |_, _, g| g as f64);
        let dw = column_sums(&dy, c, |r, j, g| g as f64 * xh(r, j) as f64);
        let count = st.count;
        let wdb: Vec<f64> = db.iter().zip(&ws).map(|(d, &w)| d * w as f64).collect();
        let wdw: Vec<f64> = dw.iter().zip(&ws).map(|(d, &w)| d * w as f64).collect();
        let m1: Vec<f32> = group_totals(&wdb, self.groups)
            .iter()
            .map(|v| (v / count) as f32)
            .collect();
        let m2: Vec<f32> = group_totals(&wdw, self.groups)
            .iter()
            .map(|v| (v / count) as f32)
            .collect();
        let mut dx = vec![0.0f32; n * c];
        pool_chunks_mut(&mut dx, c * ROWS_PER_TASK, |k, dc| {
            let off = k * c * ROWS_PER_TASK;
            let (xc, yc) = (&xs[off..][..dc.len()], &dy[off..][..dc.len()]);
            for ((d_row, x_row), y_row) in dc.chunks_mut(c).zip(xc.chunks(c)).zip(yc.chunks(c)) {
                for (j, ((d, &v), &g)) in d_row.iter_mut().zip(x_row).zip(y_row).enumerate() {
                    let xh = (v - st.mean[j]) * st.rstd[j];
                    *d = (g * ws[j] - m1[j] - xh * m2[j]) * st.rstd[j];
                }
            }
        });
        let dev = x.device();
        let to = |v: Vec<f64>| {
            Tensor::from_vec(v.iter().map(|&x| x as f32).collect::<Vec<f32>>(), c, dev)
        };
        Ok((
            Some(Tensor::from_vec(dx, (n, c), dev)?),
            Some(to(dw)?.reshape(w.shape())?),
            Some(to(db)?.reshape(w.shape())?),
        ))
    }
}

/// GroupNorm of `x` (`[n, c]`) in `groups` channel groups over all points, then the
/// per-channel affine map, then (with `slope`) LeakyReLU; differentiable in `x`,
/// `weight` and `bias` (f32).
pub fn group_norm(
    x: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    groups: usize,
    eps: f64,
    slope: Option<f32>,
) -> Result<Tensor> {
    x.contiguous()?.apply_op3(
        &weight.contiguous()?,
        &bias.contiguous()?,
        GroupNormOp { groups, eps, slope },
    )
}
