//! Sinusoidal embedding and GeoTransformer's geometric structure embedding
//! (`transformer.embedding.{proj_d,proj_a}`), docs/method.md §8.

use std::sync::Arc;

use candle_core::{DType, Device, Tensor, D};
use candle_nn::VarBuilder;
use d3former_common::nn::Linear;

use crate::attention::torch_linear;
use crate::config::AngleReduction;
use crate::geometry::GeoIndices;
use crate::lerp_table::{second_derivative_bound, step_for_tolerance};
use crate::lookup_op::GeoLookup;

/// `omega_t = exp(-2t ln(10000) / d)`, `t = 0 .. d/2`.
pub fn omegas(d: usize) -> Vec<f32> {
    (0..d / 2)
        .map(|t| (-((2 * t) as f64) * 10000f64.ln() / d as f64).exp() as f32)
        .collect()
}

/// Interleaved sinusoidal embedding `[sin(w_0 x), cos(w_0 x), sin(w_1 x), ...]`.
///
/// # Shapes
/// `x`: any shape `[..]` -> `[.., d]`.
pub fn sinusoidal(x: &Tensor, d: usize) -> candle_core::Result<Tensor> {
    let w = Tensor::new(omegas(d).as_slice(), x.device())?.to_dtype(x.dtype())?; // [d/2]
    let mut shape = x.dims().to_vec();
    let arg = x.unsqueeze(D::Minus1)?.broadcast_mul(&w)?; // [.., d/2]
    let emb = Tensor::stack(&[arg.sin()?, arg.cos()?], D::Minus1)?; // [.., d/2, 2]
    shape.push(d);
    emb.reshape(shape)
}

/// Differentiable sample tables (`[rows, d]`) of one cloud + the lookup geometry.
#[derive(Clone, Debug)]
pub struct LookupTables {
    pub dist: Tensor,
    pub angle: Tensor,
    pub op: GeoLookup,
}

/// How finely [`GeoEmbedding::lookup_tables`] samples: the largest step within
/// `tolerance`, clamped to `[min, max]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TableSteps {
    /// Largest interpolation error per embedding component.
    pub tolerance: f32,
    pub min: f32,
    pub max: f32,
}

impl TableSteps {
    /// Inference: the config's tolerance (2.5e-5) met down to `1/1024` (the bound
    /// [`step_for_tolerance`] keeps).
    pub const INFERENCE: TableSteps = TableSteps {
        tolerance: 2.5e-5,
        min: 0.0,
        max: 0.05,
    };
    /// Training: at least `1/256`, so the tables' backward (one row per sample) stays
    /// small.
    pub const TRAINING: TableSteps = TableSteps {
        tolerance: 2.5e-5,
        min: 1.0 / 256.0,
        max: 0.05,
    };
}

/// `r_ij = W_D emb(rho_ij) + reduce_m W_A emb(theta_ij^m)`.
#[derive(Clone, Debug)]
pub struct GeoEmbedding {
    proj_d: Linear,
    proj_a: Linear,
    d: usize,
    reduction: AngleReduction,
}

impl GeoEmbedding {
    pub fn new(vb: VarBuilder, d: usize, reduction: AngleReduction) -> candle_core::Result<Self> {
        Ok(Self {
            proj_d: torch_linear(d, d, vb.pp("proj_d"))?,
            proj_a: torch_linear(d, d, vb.pp("proj_a"))?,
            d,
            reduction,
        })
    }

    /// The direct (differentiable) formula.
    ///
    /// # Shapes
    /// returns `[n, n, d]`.
    pub fn forward_direct(&self, g: &GeoIndices, dev: &Device) -> candle_core::Result<Tensor> {
        let (n, k) = (g.n, g.k);
        let rho = Tensor::from_slice(&g.rho, (n, n), dev)?;
        let theta = Tensor::from_slice(&g.theta, (n, n, k), dev)?;
        let d_emb = self.proj_d.forward(&sinusoidal(&rho, self.d)?)?; // [n, n, d]
        let a_emb = self.proj_a.forward(&sinusoidal(&theta, self.d)?)?; // [n, n, k, d]
        let a_red = match self.reduction {
            AngleReduction::Max => a_emb.max(2)?,
            AngleReduction::Mean => a_emb.mean(2)?,
        }; // [n, n, d]
        d_emb + a_red
    }

    /// The interpolated embedding (see [`crate::lookup_op`]): sample tables as candle
    /// tensors + one custom op, differentiable.
    ///
    /// # Shapes
    /// returns `[n, n, d]`.
    pub fn forward_lookup(
        &self,
        g: &GeoIndices,
        angle_max: f32,
        steps: TableSteps,
    ) -> candle_core::Result<Tensor> {
        let t = self.lookup_tables(g, angle_max, steps)?;
        t.dist.apply_op2(&t.angle, t.op)
    }

    /// The sample tables of `W_D emb(x) + b_D` on `[0, rho_max]` and of `W_A emb(x) + b_A`
    /// on `[0, angle_max]` for [`crate::lookup_op::GeoScores`], the one position-score
    /// kernel of inference and training. Each step is the largest whose interpolation
    /// error is at most `steps.tolerance` per component, within `steps`' bounds.
    pub fn lookup_tables(
        &self,
        g: &GeoIndices,
        angle_max: f32,
        steps: TableSteps,
    ) -> candle_core::Result<LookupTables> {
        let mut one = self.shared_lookup_tables(&[Arc::new(g.clone())], angle_max, steps)?;
        Ok(one.remove(0))
    }

    /// [`Self::lookup_tables`] of several clouds from one pair of tables (sampled once,
    /// up to the largest distance of them all).
    pub fn shared_lookup_tables(
        &self,
        clouds: &[Arc<GeoIndices>],
        angle_max: f32,
        steps: TableSteps,
    ) -> candle_core::Result<Vec<LookupTables>> {
        let sample = |proj: &Linear, x_max: f32| -> candle_core::Result<(Tensor, f32)> {
            let w = proj
                .weight()
                .to_dtype(DType::F32)?
                .flatten_all()?
                .to_vec1::<f32>()?;
            let bound = second_derivative_bound(&w, self.d);
            let step = step_for_tolerance(bound, steps.tolerance, steps.max).max(steps.min);
            let rows = (x_max.max(0.0) / step).ceil() as usize + 2;
            let xs: Vec<f32> = (0..rows).map(|r| r as f32 * step).collect();
            let x = Tensor::from_slice(&xs, rows, proj.weight().device())?;
            Ok((proj.forward(&sinusoidal(&x, self.d)?)?, step)) // [rows, d]
        };
        let rho_max = clouds.iter().map(|g| g.rho_max()).fold(0.0, f32::max);
        let (td, step_d) = sample(&self.proj_d, rho_max)?;
        let (ta, step_a) = sample(&self.proj_a, angle_max)?;
        Ok(clouds
            .iter()
            .map(|g| LookupTables {
                dist: td.clone(),
                angle: ta.clone(),
                op: GeoLookup {
                    geo: g.clone(),
                    step_d,
                    step_a,
                    reduction: self.reduction,
                },
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::geo_indices;
    use candle_nn::VarMap;

    #[test]
    fn sinusoid_is_interleaved() {
        let x = Tensor::new(&[2.0f32], &Device::Cpu).unwrap();
        let e = sinusoidal(&x, 4).unwrap().to_vec2::<f32>().unwrap();
        let w1 = (-2.0f64 * 10000f64.ln() / 4.0).exp() as f32; // 0.01
        let want = [2f32.sin(), 2f32.cos(), (2.0 * w1).sin(), (2.0 * w1).cos()];
        for (a, b) in e[0].iter().zip(want) {
            assert!((a - b).abs() < 1e-6);
        }
    }

    #[test]
    fn tables_equal_direct_formula() {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
        let d = 32;
        let emb = GeoEmbedding::new(vb, d, AngleReduction::Max).unwrap();
        // Scale weights up (x8) so the check is not flattered by tiny weights.
        for v in vm.all_vars() {
            v.set(&(v.as_tensor() * 8.0).unwrap()).unwrap();
        }
        let pts: Vec<[f32; 3]> = (0..9)
            .map(|i| {
                let t = i as f32;
                [(t * 0.7).sin() * 1.3, (t * 1.1).cos() * 0.9, t * 0.21]
            })
            .collect();
        let g = geo_indices(&pts, 0.2, 15.0, 3);
        let direct = emb
            .forward_direct(&g, &Device::Cpu)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let r = emb
            .forward_lookup(&g, 12.0, TableSteps::INFERENCE)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let worst = r
            .iter()
            .zip(&direct)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-4, "max |tabulated - direct| = {worst}");
    }

    /// The training lookup equals the direct formula to 1e-4, and so do the
    /// gradients of a loss through it with respect to `W_D`, `W_A`, `b_D`, `b_A`.
    #[test]
    fn lookup_equals_direct_formula_with_gradients() {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
        let d = 16;
        let emb = GeoEmbedding::new(vb, d, AngleReduction::Max).unwrap();
        // Fixed weights (the init is unseeded): with random ones a near-tie of two
        // angle embeddings, closer than the tables' error, made the max pick different
        // winners in the two paths now and then. Scale: 4x the init's bound.
        let mut vars: Vec<_> = vm.data().lock().unwrap().clone().into_iter().collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        for (k, (_, v)) in vars.iter().enumerate() {
            let len = v.as_tensor().elem_count();
            let step = 0.37 + 0.11 * k as f32;
            let vals =
                d3former_common::candle_ops::check::values(len, step, 4.0 / (d as f32).sqrt());
            v.set(&Tensor::from_vec(vals, v.shape(), &Device::Cpu).unwrap())
                .unwrap();
        }
        let pts: Vec<[f32; 3]> = (0..7)
            .map(|i| {
                let t = i as f32;
                [(t * 0.9).sin(), (t * 1.3).cos() * 0.8, t * 0.17]
            })
            .collect();
        let g = geo_indices(&pts, 0.2, 15.0, 3);
        // Pairs (i, i) have all k angles 0, a tie that candle's max backward
        // credits to every tied input: weight them 0 so both paths agree.
        let n = g.n;
        let wv: Vec<f32> = (0..n * n * d)
            .map(|e| {
                if (e / d) / n == (e / d) % n {
                    0.0
                } else {
                    (e as f32 * 1e-3 - 0.2).sin()
                }
            })
            .collect();
        let wts = Tensor::from_vec(wv, (n, n, d), &Device::Cpu).unwrap();
        let run = |lookup: bool| {
            let r = if lookup {
                let steps = TableSteps {
                    tolerance: 1e-6,
                    ..TableSteps::TRAINING
                };
                emb.forward_lookup(&g, 12.0, steps).unwrap()
            } else {
                emb.forward_direct(&g, &Device::Cpu).unwrap()
            };
            let loss = (&r * &wts).unwrap().sum_all().unwrap();
            let grads = loss.backward().unwrap();
            let gs: Vec<Vec<f32>> = vm
                .all_vars()
                .iter()
                .map(|v| {
                    grads
                        .get(v.as_tensor())
                        .unwrap()
                        .flatten_all()
                        .unwrap()
                        .to_vec1::<f32>()
                        .unwrap()
                })
                .collect();
            (r.flatten_all().unwrap().to_vec1::<f32>().unwrap(), gs)
        };
        let ((ra, ga), (rb, gb)) = (run(true), run(false));
        let worst = ra
            .iter()
            .zip(&rb)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-4, "max |lookup - direct| = {worst}");
        for (a, b) in ga.iter().zip(&gb) {
            let scale = b.iter().fold(0.0f32, |m, x| m.max(x.abs()));
            let diff = a
                .iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0f32, f32::max);
            assert!(
                diff <= 1e-3 * scale + 1e-4,
                "gradient diff {diff} at scale {scale}"
            );
        }
    }
}
