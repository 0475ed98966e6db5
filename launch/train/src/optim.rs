//! Adam / AdamW with serialisable state, the per-epoch LR schedule and gradient-norm
//! clipping (candle has neither schedule nor clipping, and `candle_nn::AdamW` keeps
//! its moments private, so `--resume` could not continue it bit for bit).
//!
//! Adam follows `torch.optim.Adam` (GeoTransformer's optimiser): with L2 weight
//! decay `g += wd * p`; `m = b1 m + (1 - b1) g`; `v = b2 v + (1 - b2) g^2`;
//! `p -= (lr / (1 - b1^t)) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)`. AdamW
//! (`decoupled_weight_decay = true`) instead scales `p *= 1 - lr * wd` first.
//! Each variable keeps its own step count `t` (a variable without gradient is
//! left alone, as torch does).

use std::collections::HashMap;

use candle_core::backprop::GradStore;
use candle_core::{DType, Result, Tensor, Var};
use serde::{Deserialize, Serialize};

/// Optimiser and schedule numbers (docs/method.md §11; defaults: Adam, lr 1e-4, weight
/// decay 1e-6 (L2, as torch's Adam), lr x 0.95 per epoch, clipping at norm 10, in
/// `configs/train/<family>.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimConfig {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub weight_decay: f64,
    /// AdamW's decoupled decay instead of Adam's L2 term.
    pub decoupled_weight_decay: bool,
    /// Multiply the LR by this every `lr_decay_epochs` epochs.
    pub lr_decay: f64,
    pub lr_decay_epochs: u64,
    /// Clip the global gradient norm to this (`<= 0` = off). GeoTransformer does not
    /// clip; the project does, as a guard on small CPU batches.
    pub grad_clip_norm: f64,
    /// Linear LR warm-up over the first this many steps of a run (0 = off).
    /// Adam's first updates move every weight by about the LR whatever its gradient's
    /// size, which is what knocked FEDL's features into the equidistant collapse within
    /// 10 steps of full-SO(3) training (models/indoor-small/MODEL_CARD.md).
    pub warmup_steps: u64,
}

impl OptimConfig {
    /// The LR of (0-based) `epoch`: `lr * lr_decay^(epoch / lr_decay_epochs)`.
    pub fn lr_at_epoch(&self, epoch: u64) -> f64 {
        let k = epoch / self.lr_decay_epochs.max(1);
        self.lr * self.lr_decay.powi(k.min(i32::MAX as u64) as i32)
    }

    /// The LR of (0-based) `step` in `epoch`: [`OptimConfig::lr_at_epoch`] times the
    /// warm-up factor `min(1, (step + 1) / warmup_steps)`.
    pub fn lr_at(&self, step: u64, epoch: u64) -> f64 {
        let warm = if self.warmup_steps == 0 {
            1.0
        } else {
            ((step + 1) as f64 / self.warmup_steps as f64).min(1.0)
        };
        self.lr_at_epoch(epoch) * warm
    }
}

struct Slot {
    name: String,
    var: Var,
    m: Tensor,
    v: Tensor,
    step: u32,
}

/// Adam over named variables (sorted by name, so the order never depends on a
/// hash map).
pub struct Adam {
    cfg: OptimConfig,
    slots: Vec<Slot>,
}

impl Adam {
    pub fn new(mut vars: Vec<(String, Var)>, cfg: &OptimConfig) -> Result<Self> {
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        let slots = vars
            .into_iter()
            .map(|(name, var)| {
                let z = var.as_tensor().zeros_like()?;
                Ok(Slot {
                    name,
                    m: z.clone(),
                    v: z,
                    var,
                    step: 0,
                })
            })
            .collect::<Result<_>>()?;
        Ok(Self {
            cfg: cfg.clone(),
            slots,
        })
    }

    pub fn vars(&self) -> Vec<&Var> {
        self.slots.iter().map(|s| &s.var).collect()
    }

    /// One update with learning rate `lr`; variables without a gradient are skipped.
    pub fn step(&mut self, grads: &GradStore, lr: f64) -> Result<()> {
        let c = &self.cfg;
        for s in &mut self.slots {
            let Some(g) = grads.get(s.var.as_tensor()) else {
                continue;
            };
            let p = s.var.as_tensor();
            let mut g = g.to_dtype(p.dtype())?;
            let mut p_new = p.clone();
            if c.weight_decay != 0.0 {
                if c.decoupled_weight_decay {
                    p_new = (p_new * (1.0 - lr * c.weight_decay))?;
                } else {
                    g = (g + (p * c.weight_decay)?)?;
                }
            }
            s.step += 1;
            let t = s.step as i32;
            // Detached: `g + p * wd` is op-tracked through the variable `p`, and an
            // attached moment would chain every step's tensors to the next (the
            // ~50 MB per step that ran training out of memory at step ~435).
            s.m = ((&s.m * c.beta1)? + (&g * (1.0 - c.beta1))?)?.detach();
            s.v = ((&s.v * c.beta2)? + (g.sqr()? * (1.0 - c.beta2))?)?.detach();
            let bc1 = 1.0 - c.beta1.powi(t);
            let bc2 = 1.0 - c.beta2.powi(t);
            let denom = ((s.v.sqrt()? / bc2.sqrt())? + c.eps)?;
            let update = ((&s.m / &denom)? * (lr / bc1))?;
            s.var.set(&(p_new - update)?.detach())?;
        }
        Ok(())
    }

    /// The state as named tensors: `adam.m.<name>`, `adam.v.<name>` and the step
    /// count `adam.step.<name>` (`u32 [1]`).
    pub fn state_tensors(&self) -> Result<HashMap<String, Tensor>> {
        let mut out = HashMap::new();
        for s in &self.slots {
            out.insert(format!("adam.m.{}", s.name), s.m.clone());
            out.insert(format!("adam.v.{}", s.name), s.v.clone());
            out.insert(
                format!("adam.step.{}", s.name),
                Tensor::new(&[s.step], s.m.device())?,
            );
        }
        Ok(out)
    }

    /// Restores what [`Adam::state_tensors`] saved; every variable must be there
    /// with its shape.
    pub fn load_state(&mut self, state: &HashMap<String, Tensor>) -> Result<()> {
        for s in &mut self.slots {
            let get = |k: &str| {
                state.get(&format!("adam.{k}.{}", s.name)).ok_or_else(|| {
                    candle_core::Error::Msg(format!("optimiser state lacks adam.{k}.{}", s.name))
                })
            };
            let (m, v) = (get("m")?, get("v")?);
            if m.shape() != s.var.shape() || v.shape() != s.var.shape() {
                candle_core::bail!(
                    "optimiser state for {} has shape {:?}, variable {:?}",
                    s.name,
                    m.shape(),
                    s.var.shape()
                );
            }
            s.m = m.to_dtype(s.var.dtype())?;
            s.v = v.to_dtype(s.var.dtype())?;
            s.step = get("step")?
                .to_dtype(DType::U32)?
                .flatten_all()?
                .to_vec1::<u32>()?
                .first()
                .copied()
                .unwrap_or(0);
        }
        Ok(())
    }
}

/// The global L2 norm of the gradients of `vars` (computed in `f64`).
pub fn grad_norm(grads: &GradStore, vars: &[&Var]) -> Result<f64> {
    let mut sum = 0f64;
    for v in vars {
        if let Some(g) = grads.get(v.as_tensor()) {
            sum += g
                .to_dtype(DType::F64)?
                .sqr()?
                .sum_all()?
                .to_scalar::<f64>()?;
        }
    }
    Ok(sum.sqrt())
}

/// Scales the gradients so that their global norm is at most `max_norm` (as
/// `torch.nn.utils.clip_grad_norm_`: factor `max_norm / (norm + 1e-6)` when above).
/// Returns the norm before clipping. `max_norm <= 0` only measures.
pub fn clip_grad_norm(grads: &mut GradStore, vars: &[&Var], max_norm: f64) -> Result<f64> {
    let norm = grad_norm(grads, vars)?;
    if max_norm > 0.0 && norm > max_norm {
        let scale = max_norm / (norm + 1e-6);
        for v in vars {
            if let Some(g) = grads.remove(v.as_tensor()) {
                grads.insert(v.as_tensor(), (g * scale)?);
            }
        }
    }
    Ok(norm)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    fn defaults() -> OptimConfig {
        crate::TrainConfig::defaults(crate::Layout::ThreeDMatch)
            .unwrap()
            .optim
    }

    fn var(v: &[f32]) -> Var {
        Var::from_tensor(&Tensor::new(v, &Device::Cpu).unwrap()).unwrap()
    }

    #[test]
    fn first_adam_step_moves_each_weight_by_lr() {
        // t = 1: m/(1-b1) = g, sqrt(v/(1-b2)) = |g|, so the step is lr * sign(g).
        let w = var(&[1.0, -2.0]);
        let cfg = OptimConfig {
            weight_decay: 0.0,
            ..defaults()
        };
        let mut opt = Adam::new(vec![("w".into(), w.clone())], &cfg).unwrap();
        let loss = (w.as_tensor() * &Tensor::new(&[3.0f32, -0.5], &Device::Cpu).unwrap())
            .unwrap()
            .sum_all()
            .unwrap();
        opt.step(&loss.backward().unwrap(), 0.1).unwrap();
        let got: Vec<f32> = w.as_tensor().to_vec1().unwrap();
        assert!(
            (got[0] - 0.9).abs() < 1e-6 && (got[1] + 1.9).abs() < 1e-6,
            "{got:?}"
        );
    }

    #[test]
    fn moments_hold_no_graph_across_steps() {
        // With weight decay `g + wd * p` is op-tracked through the variable; the
        // moments must not be, or every step's tensors stay alive (memory grows
        // without bound over a training run).
        let w = var(&[0.5, -1.5]);
        let cfg = OptimConfig {
            weight_decay: 1e-2,
            decoupled_weight_decay: false,
            ..defaults()
        };
        let mut opt = Adam::new(vec![("w".into(), w.clone())], &cfg).unwrap();
        for _ in 0..3 {
            let l = w.as_tensor().sqr().unwrap().sum_all().unwrap();
            opt.step(&l.backward().unwrap(), 0.01).unwrap();
        }
        for s in &opt.slots {
            assert!(
                !s.m.track_op() && !s.v.track_op(),
                "Adam moments keep a backprop graph"
            );
        }
        assert!(w.as_tensor().is_variable());
    }

    #[test]
    fn state_round_trip_continues_identically() {
        let cfg = defaults();
        let steps = |w: &Var, opt: &mut Adam, n: usize| {
            for _ in 0..n {
                let l = (w.as_tensor().sqr().unwrap().sum_all().unwrap() * 100.0).unwrap();
                opt.step(&l.backward().unwrap(), 0.01).unwrap();
            }
        };
        let w = var(&[0.5, -1.5, 2.0]);
        let mut opt = Adam::new(vec![("w".into(), w.clone())], &cfg).unwrap();
        steps(&w, &mut opt, 6);
        let straight: Vec<f32> = w.as_tensor().to_vec1().unwrap();
        assert_ne!(straight, vec![0.5, -1.5, 2.0]);
        // 3 steps, save, rebuild from the saved numbers, 3 more.
        let w = var(&[0.5, -1.5, 2.0]);
        let mut opt = Adam::new(vec![("w".into(), w.clone())], &cfg).unwrap();
        steps(&w, &mut opt, 3);
        let state = opt.state_tensors().unwrap();
        let w2 = var(&w.as_tensor().to_vec1::<f32>().unwrap());
        let mut opt2 = Adam::new(vec![("w".into(), w2.clone())], &cfg).unwrap();
        opt2.load_state(&state).unwrap();
        steps(&w2, &mut opt2, 3);
        assert_eq!(straight, w2.as_tensor().to_vec1::<f32>().unwrap());
        // Without the state the continuation differs (bias correction restarts).
        let w3 = var(&w.as_tensor().to_vec1::<f32>().unwrap());
        let mut opt3 = Adam::new(vec![("w".into(), w3.clone())], &cfg).unwrap();
        steps(&w3, &mut opt3, 3);
        assert_ne!(straight, w3.as_tensor().to_vec1::<f32>().unwrap());
    }

    #[test]
    fn clipping_scales_to_the_max_norm_and_schedule_decays() {
        let a = var(&[3.0]);
        let b = var(&[4.0]);
        let loss = (a.as_tensor().sqr().unwrap() * 0.5)
            .unwrap()
            .sum_all()
            .unwrap()
            + (b.as_tensor().sqr().unwrap() * 0.5)
                .unwrap()
                .sum_all()
                .unwrap();
        let mut g = loss.unwrap().backward().unwrap();
        let norm = clip_grad_norm(&mut g, &[&a, &b], 1.0).unwrap();
        assert!((norm - 5.0).abs() < 1e-9);
        assert!((grad_norm(&g, &[&a, &b]).unwrap() - 1.0).abs() < 1e-5);
        let cfg = defaults();
        assert_eq!(cfg.lr_at_epoch(0), 1e-4);
        assert!((cfg.lr_at_epoch(2) - 1e-4 * 0.9025).abs() < 1e-15);
        assert_eq!(cfg.lr_at(0, 0), 1e-4);
        let warm = OptimConfig {
            warmup_steps: 100,
            ..cfg
        };
        assert!(
            (warm.lr_at(0, 0) - 1e-6).abs() < 1e-18 && (warm.lr_at(49, 0) - 5e-5).abs() < 1e-15
        );
        assert_eq!(warm.lr_at(100, 0), 1e-4);
    }
}
