//! The geometric structure embedding without the `[N, N, k, d]` tensor: one position-score
//! kernel ([`GeoScores`]) for inference (called without its backward) and training.
//!
//! `W_D emb(rho) + b_D` and `W_A emb(theta) + b_A` are sampled on uniform grids as
//! candle tensors (so gradients reach `W` and `b`), and one custom op interpolates
//! them: `r_ij = lerp_D(rho_ij) + reduce_m lerp_A(theta_ij^m)`. Its backward
//! scatters `dL/dr` into the two sample tables (recomputing the max's winners, so
//! nothing but the output is stored). Memory: `[N, N, d]` for `r`; work
//! `O(N^2 k d)`. Error against the direct formula: the tables' interpolation bound
//! (see [`crate::lerp_table`]).
//!
//! The backward sums over fixed row chunks and then adds the chunks in order, so
//! gradients are bit-identical on any thread count.

use std::sync::Arc;

use candle_core::{CpuStorage, CustomOp2, Layout, Result, Shape, Tensor};
use d3former_common::candle_ops::{pool_chunks_mut, pool_map};

use crate::config::AngleReduction;
use crate::geometry::GeoIndices;
use crate::scores_kernels::{scores_grad_rows, scores_row, GradOut};
#[cfg(test)]
use crate::simd::dot8;
use crate::simd::heads_major;

/// Row chunks of the backward's partial sums (fixed: thread-count independent).
const CHUNKS: usize = 16;

/// Grid position of `x` in a table of `rows` samples with `step`: `(g, t)` with
/// `x ~ (1 - t) f_g + t f_{g+1}` (clamped to the table).
#[inline(always)]
fn cell(x: f32, inv_step: f32, rows: usize) -> (usize, f32) {
    let segments = rows.saturating_sub(1).max(1);
    let u = (x * inv_step).clamp(0.0, segments as f32);
    let g = (u as usize).min(segments - 1);
    (g, u - g as f32)
}

/// `r = lerp_D(rho) + reduce_m lerp_A(theta^m)` over sample tables.
#[derive(Clone, Debug)]
pub struct GeoLookup {
    pub geo: Arc<GeoIndices>,
    pub step_d: f32,
    pub step_a: f32,
    pub reduction: AngleReduction,
}

fn contiguous<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> Result<&'a [f32]> {
    d3former_common::candle_ops::contiguous_f32(s, l, "geo-lookup", &format_args!("{what} table"))
}

impl GeoLookup {
    /// Value of pair `p = i n + j` into `out` (`[d]`), with caller-owned scratch
    /// (`acc`, `win`: `[d]`; `win` gets the index `m` of the max per channel).
    /// Branch-free over `d` (selects, not jumps) so it vectorises.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn eval_with(
        &self,
        td: &[f32],
        ta: &[f32],
        d: usize,
        p: usize,
        out: &mut [f32],
        acc: &mut [f32],
        win: &mut [u8],
    ) {
        let (rows_d, rows_a) = (td.len() / d, ta.len() / d);
        let k = self.geo.k;
        let is_max = self.reduction == AngleReduction::Max;
        acc.fill(if is_max { f32::NEG_INFINITY } else { 0.0 });
        win.fill(0);
        for m in 0..k {
            let (ga, tm) = cell(self.geo.theta[p * k + m], 1.0 / self.step_a, rows_a);
            let (x, y) = (&ta[ga * d..(ga + 1) * d], &ta[(ga + 1) * d..(ga + 2) * d]);
            if is_max {
                let m = m as u8;
                for (((a, w), x), y) in acc.iter_mut().zip(win.iter_mut()).zip(x).zip(y) {
                    let f = x + tm * (y - x);
                    let better = f > *a;
                    *a = if better { f } else { *a };
                    *w = if better { m } else { *w };
                }
            } else {
                acc.iter_mut()
                    .zip(x)
                    .zip(y)
                    .for_each(|((a, x), y)| *a += x + tm * (y - x));
            }
        }
        let scale = if is_max { 1.0 } else { 1.0 / k.max(1) as f32 };
        let (g, t) = cell(self.geo.rho[p], 1.0 / self.step_d, rows_d);
        let (a, b) = (&td[g * d..(g + 1) * d], &td[(g + 1) * d..(g + 2) * d]);
        for (((o, a), b), r) in out.iter_mut().zip(a).zip(b).zip(acc.iter()) {
            *o = a + t * (b - a) + r * scale;
        }
    }

    /// Adds `g` (`dL/dr_p`, `[d]`) into the table gradients at `r_p`'s cells
    /// (`win` from [`Self::eval_with`] at the same `p`).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn scatter(&self, d: usize, p: usize, g: &[f32], win: &[u8], gd: &mut [f32], ga: &mut [f32]) {
        let (rows_d, rows_a) = (gd.len() / d, ga.len() / d);
        let k = self.geo.k;
        let is_max = self.reduction == AngleReduction::Max;
        let scale = if is_max { 1.0 } else { 1.0 / k.max(1) as f32 };
        let (cg, t) = cell(self.geo.rho[p], 1.0 / self.step_d, rows_d);
        let (lo, hi) = gd[cg * d..(cg + 2) * d].split_at_mut(d);
        for ((lo, hi), g) in lo.iter_mut().zip(hi.iter_mut()).zip(g) {
            *lo += (1.0 - t) * g;
            *hi += t * g;
        }
        for m in 0..k {
            let (cg, t) = cell(self.geo.theta[p * k + m], 1.0 / self.step_a, rows_a);
            let (lo, hi) = ga[cg * d..(cg + 2) * d].split_at_mut(d);
            if is_max {
                let m = m as u8;
                for (((lo, hi), g), w) in lo.iter_mut().zip(hi.iter_mut()).zip(g).zip(win) {
                    let v = if *w == m { *g } else { 0.0 };
                    *lo += (1.0 - t) * v;
                    *hi += t * v;
                }
            } else {
                for ((lo, hi), g) in lo.iter_mut().zip(hi.iter_mut()).zip(g) {
                    let v = g * scale;
                    *lo += (1.0 - t) * v;
                    *hi += t * v;
                }
            }
        }
    }
}

/// The backward's per-chunk buffers (`dq` rows, both tables' partial sums), kept between
/// calls. Freshly allocated on every call (16 chunks x the two tables, ~12 MB at 400
/// superpoints, up to ~80 MB with the training tables' finest step), their pages faulted
/// in anew each time: ~10-30 % of the backward's time in the kernel's page-fault and
/// TLB-shootdown paths (`perf record` on `cargo bench -p d3former-fedl --bench fedl --
/// geo_scores_backward`). Reused, they are only cleared. One set serves one call at a
/// time; a concurrent call allocates its own.
type Partials = Vec<(Vec<f32>, Vec<f32>, Vec<f32>)>;
static PARTIALS: std::sync::Mutex<Partials> = std::sync::Mutex::new(Vec::new());

fn take_partials() -> Partials {
    PARTIALS
        .lock()
        .map(|mut p| std::mem::take(&mut *p))
        .unwrap_or_default()
}

fn give_back_partials(parts: Partials) {
    if let Ok(mut p) = PARTIALS.lock() {
        *p = parts;
    }
}

/// Position scores of geometric self-attention straight from the sample tables:
/// `s[h, i, j] = qt[h, i] . r_ij` with `r_ij` interpolated on the fly (never stored).
/// Inputs `qt` `[H, n, d]` (`(W_P^h)^T q^h`), `table_d`, `table_a`; output `[H, n, n]`.
/// Memory `O(H N^2)`; work `O(N^2 (k + 1 + H) d)` forward, about twice that backward.
#[derive(Clone, Debug)]
pub struct GeoScores(pub GeoLookup);

impl candle_core::CustomOp3 for GeoScores {
    fn name(&self) -> &'static str {
        "geo-scores"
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
        let (heads, n, d) = l1.shape().dims3()?;
        let ((rows_d, d2), (rows_a, d3)) = (l2.shape().dims2()?, l3.shape().dims2()?);
        let lk = &self.0;
        if n != lk.geo.n || d != d2 || d != d3 || rows_d < 2 || rows_a < 2 || lk.geo.k > 255 {
            candle_core::bail!(
                "geo-scores: qt {:?}, tables [{rows_d}, {d2}] / [{rows_a}, {d3}], {} points",
                l1.shape().dims(),
                lk.geo.n
            );
        }
        let (qt, td, ta) = (
            contiguous(s1, l1, "qt")?,
            contiguous(s2, l2, "distance")?,
            contiguous(s3, l3, "angle")?,
        );
        // Each table as (value, forward difference) blocks, so that one lookup reads one
        // contiguous `2 d` block and interpolates with one multiply-add per component.
        let (bd, ba) = (Blocks::new(td, d, lk.step_d), Blocks::new(ta, d, lk.step_a));
        let rows: Vec<Vec<f32>> = pool_map(n, |i| scores_row(lk, qt, &bd, &ba, heads, i));
        Ok((
            CpuStorage::F32(heads_major(&rows, heads, n)),
            Shape::from((heads, n, n)),
        ))
    }

    fn bwd(
        &self,
        qt: &Tensor,
        table_d: &Tensor,
        table_a: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (heads, n, d) = qt.dims3()?;
        let (rows_d, rows_a) = (table_d.dim(0)?, table_a.dim(0)?);
        let lk = &self.0;
        let q = qt.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let td = table_d.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let ta = table_a.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let g = grad_res.contiguous()?.flatten_all()?.to_vec1::<f32>()?; // [H, n, n]
        let _span = d3former_common::profile::span("backward.geo_scores")
            .flops(|| 2 * crate::flops::geo_scores(n, d, heads, lk.geo.k));
        let per_chunk = n.div_ceil(CHUNKS).max(1);
        let chunk_rows = |ch: usize| ((ch * per_chunk).min(n), ((ch + 1) * per_chunk).min(n));
        let (bd, ba) = (
            Blocks::new(&td, d, lk.step_d),
            Blocks::new(&ta, d, lk.step_a),
        );
        // Per chunk of rows: its dq rows and its partial sums of both table gradients,
        // in buffers kept from the last call (see `PARTIALS`).
        let mut parts = take_partials();
        parts.resize_with(CHUNKS, Default::default);
        for (ch, (dq, pd, pa)) in parts.iter_mut().enumerate() {
            let (lo, hi) = chunk_rows(ch);
            let rows = hi - lo;
            for (buf, len) in [(dq, rows * heads * d), (pd, rows_d * d), (pa, rows_a * d)] {
                buf.clear();
                buf.resize(len, 0.0);
            }
        }
        pool_chunks_mut(&mut parts, 1, |ch, part| {
            let (dq, pd, pa) = &mut part[0];
            let rows = chunk_rows(ch);
            let out = GradOut {
                dq,
                table_d: pd,
                table_a: pa,
            };
            scores_grad_rows(lk, &q, &bd, &ba, &g, heads, rows, out);
        });
        let mut dqt = vec![0.0f32; heads * n * d];
        let (mut gd, mut ga) = (vec![0.0f32; rows_d * d], vec![0.0f32; rows_a * d]);
        for (ch, (dq, pd, pa)) in parts.iter().enumerate() {
            let lo = chunk_rows(ch).0;
            for (ii, rows) in dq.chunks(heads * d).enumerate() {
                for h in 0..heads {
                    dqt[(h * n + lo + ii) * d..(h * n + lo + ii + 1) * d]
                        .copy_from_slice(&rows[h * d..(h + 1) * d]);
                }
            }
            gd.iter_mut().zip(pd.iter()).for_each(|(a, b)| *a += b);
            ga.iter_mut().zip(pa.iter()).for_each(|(a, b)| *a += b);
        }
        give_back_partials(parts);
        let dev = qt.device();
        Ok((
            Some(Tensor::from_vec(dqt, (heads, n, d), dev)?),
            Some(Tensor::from_vec(gd, (rows_d, d), dev)?),
            Some(Tensor::from_vec(ga, (rows_a, d), dev)?),
        ))
    }
}

impl CustomOp2 for GeoLookup {
    fn name(&self) -> &'static str {
        "geo-lookup"
    }

    /// # Shapes
    /// `table_d`: `[rows_d, d]`, `table_a`: `[rows_a, d]` -> `[n, n, d]`.
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (rows_d, d) = l1.shape().dims2()?;
        let (rows_a, d2) = l2.shape().dims2()?;
        if d != d2 || rows_d < 2 || rows_a < 2 || self.geo.k > 255 {
            candle_core::bail!("geo-lookup: tables [{rows_d}, {d}] and [{rows_a}, {d2}] (need >= 2 rows, same width, k <= 255)");
        }
        let (td, ta) = (
            contiguous(s1, l1, "distance")?,
            contiguous(s2, l2, "angle")?,
        );
        let n = self.geo.n;
        let mut out = vec![0.0f32; n * n * d];
        if d > 0 {
            pool_chunks_mut(&mut out, n * d, |i, row| {
                lookup_row(self, td, ta, d, i, row)
            });
        }
        Ok((CpuStorage::F32(out), Shape::from((n, n, d))))
    }

    fn bwd(
        &self,
        table_d: &Tensor,
        table_a: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let (rows_d, d) = table_d.dims2()?;
        let rows_a = table_a.dim(0)?;
        let td = table_d.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let ta = table_a.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let grad = grad_res.contiguous()?.flatten_all()?.to_vec1::<f32>()?; // [n, n, d]
        let n = self.geo.n;
        let per_chunk = n.div_ceil(CHUNKS).max(1);
        let partial: Vec<(Vec<f32>, Vec<f32>)> = pool_map(CHUNKS, |ch| {
            lookup_grad_rows(
                self,
                &td,
                &ta,
                &grad,
                d,
                (ch * per_chunk).min(n),
                ((ch + 1) * per_chunk).min(n),
            )
        });
        let (mut gd, mut ga) = (vec![0.0f32; rows_d * d], vec![0.0f32; rows_a * d]);
        for (pd, pa) in &partial {
            gd.iter_mut().zip(pd).for_each(|(a, b)| *a += b);
            ga.iter_mut().zip(pa).for_each(|(a, b)| *a += b);
        }
        let dev = table_d.device();
        Ok((
            Some(Tensor::from_vec(gd, (rows_d, d), dev)?.to_dtype(table_d.dtype())?),
            Some(Tensor::from_vec(ga, (rows_a, d), dev)?.to_dtype(table_a.dtype())?),
        ))
    }
}

// The per-row kernels, each compiled for AVX2 and for the baseline (see
// `avx2_dispatch!`): same operations in the same order, bit-identical results.

/// A sample table `[rows, d]` as `rows - 1` blocks `[value_g, value_{g+1} - value_g]`.
pub(crate) struct Blocks {
    data: Vec<f32>,
    pub(crate) d: usize,
    segments: usize,
    inv_step: f32,
}

impl Blocks {
    pub(crate) fn new(table: &[f32], d: usize, step: f32) -> Self {
        let segments = (table.len() / d.max(1)).saturating_sub(1).max(1);
        let mut data = Vec::with_capacity(segments * 2 * d);
        for g in 0..segments {
            let (a, b) = (&table[g * d..(g + 1) * d], &table[(g + 1) * d..(g + 2) * d]);
            data.extend_from_slice(a);
            data.extend(a.iter().zip(b).map(|(x, y)| y - x));
        }
        Self {
            data,
            d,
            segments,
            inv_step: 1.0 / step,
        }
    }

    /// Rows of the table the blocks were made of.
    pub(crate) fn rows(&self) -> usize {
        self.segments + 1
    }

    /// The cell `g` of `x` and the weight `t` ([`cell`] of this table).
    #[inline(always)]
    pub(crate) fn cell(&self, x: f32) -> (usize, f32) {
        cell(x, self.inv_step, self.rows())
    }

    /// Cell `g`'s block: the values at `g` and their differences to `g + 1`.
    #[inline(always)]
    pub(crate) fn block(&self, g: usize) -> (&[f32], &[f32]) {
        self.data[g * 2 * self.d..(g + 1) * 2 * self.d].split_at(self.d)
    }

    /// The block of `x` (clamped to the table, as [`cell`]) and the weight `t`.
    #[inline(always)]
    pub(crate) fn lookup(&self, x: f32) -> (&[f32], &[f32], f32) {
        let (g, t) = self.cell(x);
        let (v, dv) = self.block(g);
        (v, dv, t)
    }
}

/// The unfused loop (the reduction into a buffer, then `r`, then one [`dot8`] per head,
/// plain multiplies and adds): the reference of the fused kernel
/// ([`crate::scores_kernels`]), which agrees with it to rounding.
#[cfg(test)]
pub(crate) fn scores_row_reference(
    lk: &GeoLookup,
    qt: &[f32],
    bd: &Blocks,
    ba: &Blocks,
    heads: usize,
    i: usize,
) -> Vec<f32> {
    let (n, k, d) = (lk.geo.n, lk.geo.k, bd.d);
    let is_max = lk.reduction == AngleReduction::Max;
    let scale = if is_max { 1.0 } else { 1.0 / k.max(1) as f32 };
    let q: Vec<&[f32]> = (0..heads)
        .map(|h| &qt[(h * n + i) * d..(h * n + i + 1) * d])
        .collect();
    let mut out = vec![0.0f32; heads * n];
    let (mut reduced, mut r) = (vec![0.0f32; d], vec![0.0f32; d]);
    for j in 0..n {
        let p = i * n + j;
        reduced.fill(if is_max { f32::NEG_INFINITY } else { 0.0 });
        for &theta in &lk.geo.theta[p * k..(p + 1) * k] {
            let (v, dv, t) = ba.lookup(theta);
            if is_max {
                reduced
                    .iter_mut()
                    .zip(v)
                    .zip(dv)
                    .for_each(|((a, v), dv)| *a = a.max(v + t * dv));
            } else {
                reduced
                    .iter_mut()
                    .zip(v)
                    .zip(dv)
                    .for_each(|((a, v), dv)| *a += v + t * dv);
            }
        }
        let (v, dv, td) = bd.lookup(lk.geo.rho[p]);
        r.iter_mut()
            .zip(v)
            .zip(dv)
            .zip(&reduced)
            .for_each(|(((r, v), dv), a)| *r = v + td * dv + a * scale);
        for (h, qh) in q.iter().enumerate() {
            out[h * n + j] = dot8(qh, &r);
        }
    }
    out
}

crate::avx2_dispatch! {
    /// Row `i` of the lookup, `[n, d]`, into `row`.
    fn lookup_row => lookup_row_impl(lk: &GeoLookup, td: &[f32], ta: &[f32], d: usize, i: usize, row: &mut [f32]) -> ()
}

#[inline(always)]
fn lookup_row_impl(lk: &GeoLookup, td: &[f32], ta: &[f32], d: usize, i: usize, row: &mut [f32]) {
    let n = lk.geo.n;
    let (mut acc, mut win) = (vec![0.0f32; d], vec![0u8; d]);
    for (j, o) in row.chunks_mut(d).enumerate() {
        lk.eval_with(td, ta, d, i * n + j, o, &mut acc, &mut win);
    }
}

crate::avx2_dispatch! {
    /// Both tables' gradient partial sums from rows `lo..hi` of `dL/dr` (`[n, n, d]`).
    fn lookup_grad_rows => lookup_grad_rows_impl(lk: &GeoLookup, td: &[f32], ta: &[f32], grad: &[f32], d: usize, lo: usize, hi: usize) -> (Vec<f32>, Vec<f32>)
}

#[inline(always)]
fn lookup_grad_rows_impl(
    lk: &GeoLookup,
    td: &[f32],
    ta: &[f32],
    grad: &[f32],
    d: usize,
    lo: usize,
    hi: usize,
) -> (Vec<f32>, Vec<f32>) {
    let n = lk.geo.n;
    let is_max = lk.reduction == AngleReduction::Max;
    let (mut gd, mut ga) = (vec![0.0f32; td.len()], vec![0.0f32; ta.len()]);
    let (mut tmp, mut acc, mut win) = (vec![0.0f32; d], vec![0.0f32; d], vec![0u8; d]);
    for i in lo..hi {
        for j in 0..n {
            let p = i * n + j;
            if is_max {
                lk.eval_with(td, ta, d, p, &mut tmp, &mut acc, &mut win);
            }
            lk.scatter(d, p, &grad[p * d..(p + 1) * d], &win, &mut gd, &mut ga);
        }
    }
    (gd, ga)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    fn geo() -> GeoIndices {
        GeoIndices {
            n: 2,
            k: 2,
            rho: vec![0.0, 0.7, 0.7, 0.0],
            theta: vec![0.1, 1.2, 0.4, 0.9, 1.4, 0.2, 0.0, 0.0],
        }
    }

    /// The op against the same interpolation written with plain arithmetic.
    #[test]
    fn forward_is_the_interpolation_by_hand() {
        let dev = Device::Cpu;
        let td = Tensor::new(&[[0.0f32, 1.0], [2.0, -1.0], [4.0, 0.0]], &dev).unwrap(); // step 0.5
        let ta = Tensor::new(&[[1.0f32, 0.0], [0.0, 2.0], [3.0, 1.0], [1.0, 1.0]], &dev).unwrap();
        let op = GeoLookup {
            geo: Arc::new(geo()),
            step_d: 0.5,
            step_a: 0.5,
            reduction: AngleReduction::Max,
        };
        let r = td.apply_op2(&ta, op).unwrap().to_vec3::<f32>().unwrap();
        // Pair (0, 1): rho 0.7 -> g 1, t 0.4: (2 + 0.4 * 2, -1 + 0.4 * 1) = (2.8, -0.6).
        // theta 0.4 -> g 0, t 0.8: (0.2, 1.6); theta 0.9 -> g 1, t 0.8: (2.4, 1.2); max (2.4, 1.6).
        let want = [2.8 + 2.4, -0.6 + 1.6];
        for c in 0..2 {
            assert!((r[0][1][c] - want[c]).abs() < 1e-6, "{:?}", r[0][1]);
        }
    }

    /// Gradients of `sum(r * w)` against central finite differences of the op itself.
    #[test]
    fn backward_matches_finite_differences() {
        let dev = Device::Cpu;
        for reduction in [AngleReduction::Max, AngleReduction::Mean] {
            let td0: Vec<f32> = (0..8).map(|e| (e as f32 * 0.37).sin()).collect();
            let ta0: Vec<f32> = (0..10).map(|e| (e as f32 * 0.61).cos()).collect();
            let wts = Tensor::new(
                (0..8)
                    .map(|e| 0.5 + e as f32 * 0.1)
                    .collect::<Vec<f32>>()
                    .as_slice(),
                &dev,
            )
            .unwrap()
            .reshape((2, 2, 2))
            .unwrap();
            let op = GeoLookup {
                geo: Arc::new(geo()),
                step_d: 0.5,
                step_a: 0.5,
                reduction,
            };
            let loss = |td: &[f32], ta: &[f32]| -> f32 {
                let a = Tensor::from_slice(td, (4, 2), &dev).unwrap();
                let b = Tensor::from_slice(ta, (5, 2), &dev).unwrap();
                (a.apply_op2(&b, op.clone()).unwrap() * &wts)
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap()
            };
            let (vd, va) = (
                Var::from_slice(&td0, (4, 2), &dev).unwrap(),
                Var::from_slice(&ta0, (5, 2), &dev).unwrap(),
            );
            let l = (vd
                .as_tensor()
                .apply_op2(va.as_tensor(), op.clone())
                .unwrap()
                * &wts)
                .unwrap()
                .sum_all()
                .unwrap();
            let grads = l.backward().unwrap();
            let grad = |v: &Var| {
                let g = grads.get(v.as_tensor()).unwrap();
                g.flatten_all().unwrap().to_vec1::<f32>().unwrap()
            };
            let (gd, ga) = (grad(&vd), grad(&va));
            let h = 1e-2;
            for (which, base, g) in [(0, &td0, &gd), (1, &ta0, &ga)] {
                for e in 0..base.len() {
                    let (mut p, mut m) = (base.clone(), base.clone());
                    p[e] += h;
                    m[e] -= h;
                    let fd = if which == 0 {
                        (loss(&p, &ta0) - loss(&m, &ta0)) / (2.0 * h)
                    } else {
                        (loss(&td0, &p) - loss(&td0, &m)) / (2.0 * h)
                    };
                    assert!(
                        (fd - g[e]).abs() < 2e-3,
                        "{reduction:?} table {which} entry {e}: fd {fd} vs {}",
                        g[e]
                    );
                }
            }
        }
    }

    /// The fused scores op against the lookup op + a batched matmul: values and
    /// gradients with respect to `qt` and both tables.
    #[test]
    fn scores_op_equals_lookup_then_matmul() {
        let dev = Device::Cpu;
        // Channels below, across and at multiples of the kernels' 8 lanes; more points
        // and angles than the hand-made indices.
        let big = |n: usize, k: usize| GeoIndices {
            n,
            k,
            rho: (0..n * n)
                .map(|e| (e as f32 * 0.29).sin().abs() * 1.6)
                .collect(),
            theta: (0..n * n * k)
                .map(|e| (e as f32 * 0.83).cos().abs() * 2.2)
                .collect(),
        };
        for (heads, d, geo) in [(2, 3, geo()), (4, 20, big(9, 3)), (6, 16, big(5, 2))] {
            scores_op_case(&dev, heads, d, Arc::new(geo));
        }
    }

    fn scores_op_case(dev: &Device, heads: usize, d: usize, geo: Arc<GeoIndices>) {
        let dev = dev.clone();
        let n = geo.n;
        for reduction in [AngleReduction::Max, AngleReduction::Mean] {
            let op = GeoLookup {
                geo: geo.clone(),
                step_d: 0.5,
                step_a: 0.5,
                reduction,
            };
            let vals =
                |len: usize, s: f32| (0..len).map(|e| (e as f32 * s).sin()).collect::<Vec<f32>>();
            let q = Var::from_slice(&vals(heads * n * d, 0.7), (heads, n, d), &dev).unwrap();
            let td = Var::from_slice(&vals(4 * d, 0.37), (4, d), &dev).unwrap();
            let ta = Var::from_slice(&vals(5 * d, 0.61), (5, d), &dev).unwrap();
            let w = Tensor::from_slice(&vals(heads * n * n, 1.3), (heads, n, n), &dev).unwrap();
            let run = |fused: bool| {
                let s = if fused {
                    q.as_tensor()
                        .apply_op3(td.as_tensor(), ta.as_tensor(), GeoScores(op.clone()))
                        .unwrap()
                } else {
                    let r = td
                        .as_tensor()
                        .apply_op2(ta.as_tensor(), op.clone())
                        .unwrap(); // [n, n, d]
                    let qt = q
                        .as_tensor()
                        .permute((1, 2, 0))
                        .unwrap()
                        .contiguous()
                        .unwrap(); // [n, d, H]
                    r.matmul(&qt)
                        .unwrap()
                        .permute((2, 0, 1))
                        .unwrap()
                        .contiguous()
                        .unwrap()
                };
                let loss = (&s * &w).unwrap().sum_all().unwrap();
                let g = loss.backward().unwrap();
                let flat = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
                (
                    flat(&s),
                    flat(g.get(q.as_tensor()).unwrap()),
                    flat(g.get(td.as_tensor()).unwrap()),
                    flat(g.get(ta.as_tensor()).unwrap()),
                )
            };
            let (a, b) = (run(true), run(false));
            for (x, y) in [(&a.0, &b.0), (&a.1, &b.1), (&a.2, &b.2), (&a.3, &b.3)] {
                for (u, v) in x.iter().zip(y) {
                    assert!((u - v).abs() < 1e-5, "{reduction:?}: {u} vs {v}");
                }
            }
        }
    }
}
