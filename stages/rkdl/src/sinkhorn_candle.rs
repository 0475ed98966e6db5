//! The differentiable (training) version of [`crate::sinkhorn`]: GeoTransformer's
//! `LearnableLogOptimalTransport` with candle ops, batched over patch pairs,
//! masked entries filled with `-1e12` as in GeoTransformer.
//!
//! [`log_optimal_transport_t`] runs the iterations as one custom op ([`SinkhornOp`])
//! whose backward is the exact reverse of the unrolled iterations (the same
//! gradient candle's autograd gives for [`log_optimal_transport_unrolled`], without
//! keeping `2 x iterations` tensors of `[B, R + 1, C + 1]` alive): the forward runs in
//! the scaling domain, and the backward reruns it, keeping only the `[R + C + 2]`
//! scalings of each iteration, then walks back through them. Masked rows and
//! columns are left out (their outputs are `-1e12`, their gradients 0).

use candle_core::{CpuStorage, CustomOp1, DType, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use crate::sinkhorn::Compact;

const INF: f64 = 1e12;

/// # Shapes
/// `scores`: `[B, R, C]`, `row_mask`: `[B, R]`, `col_mask`: `[B, C]` (u8/f32, 1 =
/// valid), `alpha`: `[]` -> `[B, R + 1, C + 1]` log assignment.
pub fn log_optimal_transport_t(
    scores: &Tensor,
    row_mask: &Tensor,
    col_mask: &Tensor,
    alpha: &Tensor,
    iterations: usize,
) -> Result<Tensor> {
    let (b, r, c) = scores.dims3()?;
    let flags = |m: &Tensor| -> Result<Vec<bool>> {
        Ok(m.to_dtype(DType::F32)?
            .flatten_all()?
            .to_vec1::<f32>()?
            .iter()
            .map(|&x| x != 0.0)
            .collect())
    };
    let op = SinkhornOp {
        batch: b,
        rows: r,
        cols: c,
        row_valid: flags(row_mask)?,
        col_valid: flags(col_mask)?,
        iterations,
    };
    padded_scores(scores, row_mask, col_mask, alpha)?.apply_op1(op)
}

/// `[B, R + 1, C + 1]`: scores with the learnable slack row/column `alpha`,
/// masked entries `-1e12`.
fn padded_scores(
    scores: &Tensor,
    row_mask: &Tensor,
    col_mask: &Tensor,
    alpha: &Tensor,
) -> Result<Tensor> {
    let (b, r, c) = scores.dims3()?;
    let dev = scores.device();
    let rm = row_mask.to_dtype(DType::F32)?;
    let cm = col_mask.to_dtype(DType::F32)?;
    let one = Tensor::ones((b, 1), DType::F32, dev)?;
    let prm = Tensor::cat(&[&rm, &one], 1)?;
    let pcm = Tensor::cat(&[&cm, &one], 1)?;
    let valid = prm.unsqueeze(2)?.broadcast_mul(&pcm.unsqueeze(1)?)?;
    let a = alpha.reshape((1, 1, 1))?;
    let z = Tensor::cat(
        &[
            &Tensor::cat(&[scores, &a.broadcast_as((b, r, 1))?], 2)?,
            &a.broadcast_as((b, 1, c + 1))?,
        ],
        1,
    )?;
    valid
        .ne(0f32)?
        .where_cond(&z, &Tensor::full(-INF as f32, z.shape(), dev)?)
}

/// The Sinkhorn iterations of one batch of padded problems as a custom op.
#[derive(Clone, Debug)]
pub struct SinkhornOp {
    pub batch: usize,
    pub rows: usize,
    pub cols: usize,
    /// `[B, R]` / `[B, C]` validity.
    pub row_valid: Vec<bool>,
    pub col_valid: Vec<bool>,
    pub iterations: usize,
}

impl SinkhornOp {
    fn compact(&self, z: &[f32], b: usize) -> Compact {
        let (r1, c1) = (self.rows + 1, self.cols + 1);
        let zb = &z[b * r1 * c1..(b + 1) * r1 * c1];
        Compact::new(
            self.rows,
            self.cols,
            |i| self.row_valid[b * self.rows + i],
            |j| self.col_valid[b * self.cols + j],
            |i, j| zb[i * c1 + j] as f64,
        )
    }

    /// Scalings `ua_t` (t = 1..T) and `vb_t` (t = 0..T), flattened per iteration.
    fn iterate(&self, p: &Compact) -> (Vec<f64>, Vec<f64>) {
        let (mr, nc) = (p.ri.len(), p.ci.len());
        let mut ua = vec![0.0f64; self.iterations * mr];
        let mut vb = vec![1.0f64; (self.iterations + 1) * nc];
        let mut col = vec![0.0f64; nc];
        for t in 0..self.iterations {
            let (v_prev, rest) = vb.split_at_mut((t + 1) * nc);
            p.step(
                &v_prev[t * nc..],
                &mut ua[t * mr..(t + 1) * mr],
                &mut rest[..nc],
                &mut col,
            );
        }
        (ua, vb)
    }
}

impl CustomOp1 for SinkhornOp {
    fn name(&self) -> &'static str {
        "sinkhorn"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let (r1, c1) = (self.rows + 1, self.cols + 1);
        if layout.shape().dims() != [self.batch, r1, c1] || self.iterations == 0 {
            candle_core::bail!(
                "sinkhorn: input {:?}, want [{}, {r1}, {c1}] and iterations > 0",
                layout.shape().dims(),
                self.batch
            );
        }
        let z = match layout.contiguous_offsets() {
            Some((a, b)) => &storage.as_slice::<f32>()?[a..b],
            None => candle_core::bail!("sinkhorn: input must be contiguous"),
        };
        let mut out = vec![-INF as f32; self.batch * r1 * c1];
        out.par_chunks_mut(r1 * c1).enumerate().for_each(|(b, o)| {
            let p = self.compact(z, b);
            let (ua, vb) = self.iterate(&p);
            let (mr, nc) = (p.ri.len(), p.ci.len());
            let (u, v) = (
                &ua[(self.iterations - 1) * mr..],
                &vb[self.iterations * nc..],
            );
            p.write_log_assignment(u, v, |i, j, x| o[i * c1 + j] = x);
        });
        Ok((CpuStorage::F32(out), Shape::from((self.batch, r1, c1))))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let _span = d3former_common::profile::span("backward.sinkhorn");
        let (r1, c1) = (self.rows + 1, self.cols + 1);
        let z = arg.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let g = grad_res.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let mut dz = vec![0.0f32; self.batch * r1 * c1];
        dz.par_chunks_mut(r1 * c1).enumerate().for_each(|(b, dzb)| {
            let p = self.compact(&z, b);
            let (ua, vb) = self.iterate(&p);
            let (mr, nc) = (p.ri.len(), p.ci.len());
            let gb = &g[b * r1 * c1..(b + 1) * r1 * c1];
            let mut d = vec![0.0f64; mr * nc];
            let (mut du, mut dv) = (vec![0.0f64; mr], vec![0.0f64; nc]);
            for (a, &i) in p.ri.iter().enumerate() {
                for (bb, &j) in p.ci.iter().enumerate() {
                    let x = gb[i * c1 + j] as f64;
                    d[a * nc + bb] = x;
                    du[a] += x;
                    dv[bb] += x;
                }
            }
            // Reverse of: u_t = log mu - LSE_j(z + v_{t-1}); v_t = log nu - LSE_i(z + u_t).
            let mut dv_prev = vec![0.0f64; nc];
            for t in (0..self.iterations).rev() {
                let u = &ua[t * mr..(t + 1) * mr];
                let (v_prev, v) = (&vb[t * nc..(t + 1) * nc], &vb[(t + 1) * nc..(t + 2) * nc]);
                for a in 0..mr {
                    let row = &p.k[a * nc..(a + 1) * nc];
                    let mut acc = 0.0;
                    for bb in 0..nc {
                        let w = row[bb] * u[a] * v[bb] / p.nu[bb]; // softmax over rows of column bb
                        acc += dv[bb] * w;
                        d[a * nc + bb] -= dv[bb] * w;
                    }
                    du[a] -= acc;
                }
                dv_prev.fill(0.0);
                for a in 0..mr {
                    let row = &p.k[a * nc..(a + 1) * nc];
                    let s = du[a] * u[a] / p.mu[a];
                    for bb in 0..nc {
                        let w = row[bb] * v_prev[bb] * s; // du_a x softmax over columns of row a
                        dv_prev[bb] -= w;
                        d[a * nc + bb] -= w;
                    }
                }
                du.fill(0.0);
                std::mem::swap(&mut dv, &mut dv_prev);
            }
            for (a, &i) in p.ri.iter().enumerate() {
                for (bb, &j) in p.ci.iter().enumerate() {
                    dzb[i * c1 + j] = d[a * nc + bb] as f32;
                }
            }
        });
        Ok(Some(Tensor::from_vec(
            dz,
            (self.batch, r1, c1),
            arg.device(),
        )?))
    }
}

/// The same computation as plain candle ops, unrolled (reference for tests).
#[cfg(test)]
pub fn log_optimal_transport_unrolled(
    scores: &Tensor,
    row_mask: &Tensor,
    col_mask: &Tensor,
    alpha: &Tensor,
    iterations: usize,
) -> Result<Tensor> {
    let (b, r, c) = scores.dims3()?;
    let dev = scores.device();
    let rm = row_mask.to_dtype(DType::F32)?; // [B, R]
    let cm = col_mask.to_dtype(DType::F32)?; // [B, C]
    let one = Tensor::ones((b, 1), DType::F32, dev)?;
    let prm = Tensor::cat(&[&rm, &one], 1)?; // [B, R+1], slack row always valid
    let pcm = Tensor::cat(&[&cm, &one], 1)?; // [B, C+1]
    let z = padded_scores(scores, row_mask, col_mask, alpha)?; // [B, R+1, C+1]
    let nr = rm.sum_keepdim(1)?; // [B, 1]
    let nc = cm.sum_keepdim(1)?; // [B, 1]
    let norm = (nr.clone() + &nc)?.log()?.neg()?; // [B, 1]
    let neg_r = Tensor::full(-INF as f32, (b, r + 1), dev)?;
    let neg_c = Tensor::full(-INF as f32, (b, c + 1), dev)?;
    let log_mu = Tensor::cat(&[&norm.broadcast_as((b, r))?, &(nc.log()? + &norm)?], 1)?;
    let log_mu = prm.ne(0f32)?.where_cond(&log_mu, &neg_r)?; // [B, R+1]
    let log_nu = Tensor::cat(&[&norm.broadcast_as((b, c))?, &(nr.log()? + &norm)?], 1)?;
    let log_nu = pcm.ne(0f32)?.where_cond(&log_nu, &neg_c)?; // [B, C+1]
    let mut u = log_mu.zeros_like()?;
    let mut v = log_nu.zeros_like()?;
    for _ in 0..iterations {
        u = (&log_mu
            - z.broadcast_add(&v.unsqueeze(1)?)?
                .log_sum_exp(candle_core::D::Minus1)?)?;
        v = (&log_nu - z.broadcast_add(&u.unsqueeze(2)?)?.log_sum_exp(1)?)?;
    }
    z.broadcast_add(&u.unsqueeze(2)?)?
        .broadcast_add(&v.unsqueeze(1)?)?
        .broadcast_sub(&norm.unsqueeze(2)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sinkhorn::{log_optimal_transport, OtProblem};
    use candle_core::Device;

    #[test]
    fn candle_and_fused_agree() {
        let dev = Device::Cpu;
        let scores: Vec<f32> = (0..24).map(|x| ((x * 5) % 7) as f32 * 0.6 - 1.5).collect(); // [2, 3, 4]
        let rm = [1u8, 1, 0, 1, 1, 1];
        let cm = [1u8, 0, 1, 1, 1, 1, 1, 0];
        let t = log_optimal_transport_t(
            &Tensor::from_slice(&scores, (2, 3, 4), &dev).unwrap(),
            &Tensor::from_slice(&rm, (2, 3), &dev).unwrap(),
            &Tensor::from_slice(&cm, (2, 4), &dev).unwrap(),
            &Tensor::new(0.7f32, &dev).unwrap(),
            100,
        )
        .unwrap();
        let t = t.to_vec3::<f32>().unwrap();
        for bi in 0..2 {
            let rmb: Vec<bool> = rm[bi * 3..bi * 3 + 3].iter().map(|&x| x == 1).collect();
            let cmb: Vec<bool> = cm[bi * 4..bi * 4 + 4].iter().map(|&x| x == 1).collect();
            let p = OtProblem {
                scores: &scores[bi * 12..bi * 12 + 12],
                rows: 3,
                cols: 4,
                row_mask: &rmb,
                col_mask: &cmb,
            };
            let f = log_optimal_transport(&p, 0.7, 100);
            for i in 0..4 {
                for j in 0..5 {
                    let valid = (i == 3 || rmb[i]) && (j == 4 || cmb[j]);
                    if valid {
                        assert!(
                            (f[i * 5 + j] - t[bi][i][j]).abs() < 1e-4,
                            "b{bi} ({i},{j}): {} vs {}",
                            f[i * 5 + j],
                            t[bi][i][j]
                        );
                    }
                }
            }
        }
    }

    /// The custom op against the unrolled candle iterations: values and the
    /// gradients with respect to the scores and alpha.
    #[test]
    fn op_equals_unrolled_with_gradients() {
        let dev = Device::Cpu;
        let (b, r, c) = (2, 3, 4);
        let s0: Vec<f32> = (0..b * r * c)
            .map(|x| ((x * 5) % 7) as f32 * 0.6 - 1.5)
            .collect();
        let rm = Tensor::from_slice(&[1u8, 1, 0, 1, 1, 1], (b, r), &dev).unwrap();
        let cm = Tensor::from_slice(&[1u8, 0, 1, 1, 1, 1, 1, 0], (b, c), &dev).unwrap();
        let valid: Vec<f32> = (0..b * (r + 1) * (c + 1))
            .map(|e| {
                let (bi, i, j) = (
                    e / ((r + 1) * (c + 1)),
                    (e / (c + 1)) % (r + 1),
                    e % (c + 1),
                );
                let rv = i == r || [1u8, 1, 0, 1, 1, 1][bi * r + i] == 1;
                let cv = j == c || [1u8, 0, 1, 1, 1, 1, 1, 0][bi * c + j] == 1;
                if rv && cv {
                    0.3 + (e % 5) as f32 * 0.2
                } else {
                    0.0
                }
            })
            .collect();
        let w = Tensor::from_vec(valid, (b, r + 1, c + 1), &dev).unwrap();
        let run = |fused: bool| {
            let sv = candle_core::Var::from_slice(&s0, (b, r, c), &dev).unwrap();
            let av = candle_core::Var::new(0.7f32, &dev).unwrap();
            let f = if fused {
                log_optimal_transport_t
            } else {
                log_optimal_transport_unrolled
            };
            let out = f(sv.as_tensor(), &rm, &cm, av.as_tensor(), 30).unwrap();
            let loss = (out.broadcast_mul(&w).unwrap().exp().unwrap() * 2.0)
                .unwrap()
                .sum_all()
                .unwrap();
            let g = loss.backward().unwrap();
            let gs = g
                .get(sv.as_tensor())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            let ga = g.get(av.as_tensor()).unwrap().to_scalar::<f32>().unwrap();
            let masked = out
                .broadcast_mul(&w.ne(0f32).unwrap().to_dtype(DType::F32).unwrap())
                .unwrap();
            (
                masked.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
                gs,
                ga,
            )
        };
        let ((oa, ga, aa), (ob, gb, ab)) = (run(true), run(false));
        for (x, y) in oa.iter().zip(&ob) {
            assert!((x - y).abs() < 1e-4, "value {x} vs {y}");
        }
        for (x, y) in ga.iter().zip(&gb) {
            assert!(
                (x - y).abs() < 1e-4 * (1.0 + y.abs()),
                "score gradient {x} vs {y}"
            );
        }
        assert!(
            (aa - ab).abs() < 1e-4 * (1.0 + ab.abs()),
            "alpha gradient {aa} vs {ab}"
        );
        assert!(
            ga.iter().any(|g| g.abs() > 1e-3),
            "the gradient is not trivially zero"
        );
    }
}
