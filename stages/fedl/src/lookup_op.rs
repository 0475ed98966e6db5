//! The geometric structure embedding for training, differentiable and without
//! the `[N, N, k, d]` tensor.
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
use rayon::prelude::*;

use crate::config::AngleReduction;
use crate::geometry::GeoIndices;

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
    let data = s.as_slice::<f32>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!("geo-lookup: {what} table must be contiguous"),
    }
}

impl GeoLookup {
    /// Value of row `i`, pair `j` into `out` (`[d]`); with `winners`, the index `m`
    /// of the max per channel.
    #[inline(always)]
    fn eval(&self, td: &[f32], ta: &[f32], d: usize, p: usize, out: &mut [f32], winners: Option<&mut [u8]>) {
        let (rows_d, rows_a) = (td.len() / d, ta.len() / d);
        let (g, t) = cell(self.geo.rho[p], 1.0 / self.step_d, rows_d);
        let (a, b) = (&td[g * d..(g + 1) * d], &td[(g + 1) * d..(g + 2) * d]);
        let k = self.geo.k;
        let is_max = self.reduction == AngleReduction::Max;
        let mut acc = vec![if is_max { f32::NEG_INFINITY } else { 0.0 }; d];
        let mut win = vec![0u8; d];
        for m in 0..k {
            let (ga, tm) = cell(self.geo.theta[p * k + m], 1.0 / self.step_a, rows_a);
            let (x, y) = (&ta[ga * d..(ga + 1) * d], &ta[(ga + 1) * d..(ga + 2) * d]);
            for c in 0..d {
                let f = x[c] + tm * (y[c] - x[c]);
                if is_max {
                    if f > acc[c] {
                        acc[c] = f;
                        win[c] = m as u8;
                    }
                } else {
                    acc[c] += f;
                }
            }
        }
        let scale = if is_max { 1.0 } else { 1.0 / k.max(1) as f32 };
        for c in 0..d {
            out[c] = a[c] + t * (b[c] - a[c]) + acc[c] * scale;
        }
        if let Some(w) = winners {
            w.copy_from_slice(&win);
        }
    }
}

impl CustomOp2 for GeoLookup {
    fn name(&self) -> &'static str {
        "geo-lookup"
    }

    /// # Shapes
    /// `table_d`: `[rows_d, d]`, `table_a`: `[rows_a, d]` -> `[n, n, d]`.
    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        let (rows_d, d) = l1.shape().dims2()?;
        let (rows_a, d2) = l2.shape().dims2()?;
        if d != d2 || rows_d < 2 || rows_a < 2 || self.geo.k > 255 {
            candle_core::bail!("geo-lookup: tables [{rows_d}, {d}] and [{rows_a}, {d2}] (need >= 2 rows, same width, k <= 255)");
        }
        let (td, ta) = (contiguous(s1, l1, "distance")?, contiguous(s2, l2, "angle")?);
        let n = self.geo.n;
        let mut out = vec![0.0f32; n * n * d];
        if d > 0 {
            out.par_chunks_mut(n * d).enumerate().for_each(|(i, row)| {
                for (j, o) in row.chunks_mut(d).enumerate() {
                    self.eval(td, ta, d, i * n + j, o, None);
                }
            });
        }
        Ok((CpuStorage::F32(out), Shape::from((n, n, d))))
    }

    fn bwd(&self, table_d: &Tensor, table_a: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let (rows_d, d) = table_d.dims2()?;
        let rows_a = table_a.dim(0)?;
        let td = table_d.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let ta = table_a.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let grad = grad_res.contiguous()?.flatten_all()?.to_vec1::<f32>()?; // [n, n, d]
        let (n, k) = (self.geo.n, self.geo.k);
        let is_max = self.reduction == AngleReduction::Max;
        let scale = if is_max { 1.0 } else { 1.0 / k.max(1) as f32 };
        let per_chunk = n.div_ceil(CHUNKS).max(1);
        let partial: Vec<(Vec<f32>, Vec<f32>)> = (0..CHUNKS)
            .into_par_iter()
            .map(|ch| {
                let (mut gd, mut ga) = (vec![0.0f32; rows_d * d], vec![0.0f32; rows_a * d]);
                let (mut tmp, mut win) = (vec![0.0f32; d], vec![0u8; d]);
                for i in (ch * per_chunk).min(n)..((ch + 1) * per_chunk).min(n) {
                    for j in 0..n {
                        let p = i * n + j;
                        let gr = &grad[p * d..(p + 1) * d];
                        let (g, t) = cell(self.geo.rho[p], 1.0 / self.step_d, rows_d);
                        for c in 0..d {
                            gd[g * d + c] += (1.0 - t) * gr[c];
                            gd[(g + 1) * d + c] += t * gr[c];
                        }
                        if is_max {
                            self.eval(&td, &ta, d, p, &mut tmp, Some(&mut win));
                        }
                        for m in 0..k {
                            let (g, t) = cell(self.geo.theta[p * k + m], 1.0 / self.step_a, rows_a);
                            for c in 0..d {
                                if is_max && win[c] as usize != m {
                                    continue;
                                }
                                let v = gr[c] * scale;
                                ga[g * d + c] += (1.0 - t) * v;
                                ga[(g + 1) * d + c] += t * v;
                            }
                        }
                    }
                }
                (gd, ga)
            })
            .collect();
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

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    fn geo() -> GeoIndices {
        GeoIndices { n: 2, k: 2, rho: vec![0.0, 0.7, 0.7, 0.0], theta: vec![0.1, 1.2, 0.4, 0.9, 1.4, 0.2, 0.0, 0.0] }
    }

    /// The op against the same interpolation written with plain arithmetic.
    #[test]
    fn forward_is_the_interpolation_by_hand() {
        let dev = Device::Cpu;
        let td = Tensor::new(&[[0.0f32, 1.0], [2.0, -1.0], [4.0, 0.0]], &dev).unwrap(); // step 0.5
        let ta = Tensor::new(&[[1.0f32, 0.0], [0.0, 2.0], [3.0, 1.0], [1.0, 1.0]], &dev).unwrap();
        let op = GeoLookup { geo: Arc::new(geo()), step_d: 0.5, step_a: 0.5, reduction: AngleReduction::Max };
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
            let wts = Tensor::new((0..8).map(|e| 0.5 + e as f32 * 0.1).collect::<Vec<f32>>().as_slice(), &dev).unwrap().reshape((2, 2, 2)).unwrap();
            let op = GeoLookup { geo: Arc::new(geo()), step_d: 0.5, step_a: 0.5, reduction };
            let loss = |td: &[f32], ta: &[f32]| -> f32 {
                let a = Tensor::from_slice(td, (4, 2), &dev).unwrap();
                let b = Tensor::from_slice(ta, (5, 2), &dev).unwrap();
                (a.apply_op2(&b, op.clone()).unwrap() * &wts).unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap()
            };
            let (vd, va) = (Var::from_slice(&td0, (4, 2), &dev).unwrap(), Var::from_slice(&ta0, (5, 2), &dev).unwrap());
            let l = (vd.as_tensor().apply_op2(va.as_tensor(), op.clone()).unwrap() * &wts).unwrap().sum_all().unwrap();
            let grads = l.backward().unwrap();
            let gd = grads.get(vd.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let ga = grads.get(va.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let h = 1e-2;
            for (which, base, g) in [(0, &td0, &gd), (1, &ta0, &ga)] {
                for e in 0..base.len() {
                    let (mut p, mut m) = (base.clone(), base.clone());
                    p[e] += h;
                    m[e] -= h;
                    let fd = if which == 0 { (loss(&p, &ta0) - loss(&m, &ta0)) / (2.0 * h) } else { (loss(&td0, &p) - loss(&td0, &m)) / (2.0 * h) };
                    assert!((fd - g[e]).abs() < 2e-3, "{reduction:?} table {which} entry {e}: fd {fd} vs {}", g[e]);
                }
            }
        }
    }
}
