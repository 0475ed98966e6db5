//! The differentiable (training) version of [`crate::sinkhorn`]: GeoTransformer's
//! `LearnableLogOptimalTransport` with candle ops, batched over patch pairs,
//! masked entries filled with `-1e12` as in GeoTransformer.

use candle_core::{DType, Result, Tensor, D};

const INF: f64 = 1e12;

/// # Shapes
/// `scores`: `[B, R, C]`, `row_mask`: `[B, R]`, `col_mask`: `[B, C]` (u8/f32, 1 =
/// valid), `alpha`: `[]` -> `[B, R + 1, C + 1]` log assignment.
pub fn log_optimal_transport_t(scores: &Tensor, row_mask: &Tensor, col_mask: &Tensor, alpha: &Tensor, iterations: usize) -> Result<Tensor> {
    let (b, r, c) = scores.dims3()?;
    let dev = scores.device();
    let rm = row_mask.to_dtype(DType::F32)?; // [B, R]
    let cm = col_mask.to_dtype(DType::F32)?; // [B, C]
    let one = Tensor::ones((b, 1), DType::F32, dev)?;
    // Padded validity: slack row / column always valid.
    let prm = Tensor::cat(&[&rm, &one], 1)?; // [B, R+1]
    let pcm = Tensor::cat(&[&cm, &one], 1)?; // [B, C+1]
    let valid = prm.unsqueeze(2)?.broadcast_mul(&pcm.unsqueeze(1)?)?; // [B, R+1, C+1]
    let a = alpha.reshape((1, 1, 1))?;
    let col = a.broadcast_as((b, r, 1))?;
    let row = a.broadcast_as((b, 1, c + 1))?;
    let z = Tensor::cat(&[&Tensor::cat(&[scores, &col], 2)?, &row], 1)?; // [B, R+1, C+1]
    let neg = Tensor::full(-INF as f32, z.shape(), dev)?;
    let z = valid.ne(0f32)?.where_cond(&z, &neg)?;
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
        u = (&log_mu - z.broadcast_add(&v.unsqueeze(1)?)?.log_sum_exp(D::Minus1)?)?;
        v = (&log_nu - z.broadcast_add(&u.unsqueeze(2)?)?.log_sum_exp(1)?)?;
    }
    z.broadcast_add(&u.unsqueeze(2)?)?.broadcast_add(&v.unsqueeze(1)?)?.broadcast_sub(&norm.unsqueeze(2)?)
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
            let p = OtProblem { scores: &scores[bi * 12..bi * 12 + 12], rows: 3, cols: 4, row_mask: &rmb, col_mask: &cmb };
            let f = log_optimal_transport(&p, 0.7, 100);
            for i in 0..4 {
                for j in 0..5 {
                    let valid = (i == 3 || rmb[i]) && (j == 4 || cmb[j]);
                    if valid {
                        assert!((f[i * 5 + j] - t[bi][i][j]).abs() < 1e-4, "b{bi} ({i},{j}): {} vs {}", f[i * 5 + j], t[bi][i][j]);
                    }
                }
            }
        }
    }
}
