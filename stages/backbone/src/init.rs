//! Seeded, order-independent parameter initialisation into a `VarMap`.
//!
//! candle's CPU RNG cannot be seeded, so `VarBuilder::from_varmap` gives different
//! weights every run. [`seeded_var_builder`] wraps a `VarMap` in a backend that draws
//! every new variable from a ChaCha8 stream seeded by `(seed, variable name)`: the same
//! seed gives the same model whatever the creation order or thread count. Tensors in
//! `initial` (e.g. a loaded safetensors file) take precedence over random init.
//! Buffers (`*.kernel_points`) are served from `initial` but never become `Var`s, so
//! an optimiser over `varmap.all_vars()` does not train them.
//!
//! [`frozen_var_builder`] is the inference variant: the `VarMap` is filled the same way
//! (for saving and counting), but the modules get detached views of the variables. An op
//! on a `Var` records its inputs for backprop, so with trainable weights every
//! intermediate of a forward pass stays alive until its output is dropped (measured: the
//! `3dmatch` backbone held ~2 GB this way); detached weights keep no graph.

use std::collections::HashMap;

use candle_core::{DType, Device, Result, Shape, Tensor, Var};
use candle_nn::init::NormalOrUniform;
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{Init, VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// True for non-trainable buffers stored with the weights (KPConv kernel points).
pub fn is_buffer(name: &str) -> bool {
    name == "kernel_points" || name.ends_with(".kernel_points")
}

/// Trainable parameter count of a `VarMap` (buffers excluded).
pub fn parameter_count(varmap: &VarMap) -> usize {
    varmap
        .data()
        .lock()
        .map(|d| {
            d.iter()
                .filter(|(k, _)| !is_buffer(k))
                .map(|(_, v)| v.elem_count())
                .sum()
        })
        .unwrap_or(0)
}

struct SeededVarMap {
    varmap: VarMap,
    seed: u64,
    initial: HashMap<String, Tensor>,
    /// Hand out detached views of the variables (inference: no backprop graph).
    frozen: bool,
}

impl SeededVarMap {
    fn serve(&self, t: &Tensor) -> Tensor {
        if self.frozen {
            t.detach()
        } else {
            t.clone()
        }
    }
}

fn name_seed(seed: u64, name: &str) -> u64 {
    // FNV-1a over the name, mixed with the seed.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325 ^ seed.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    for b in name.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// Draws `shape` values of `init` from the stream of `(seed, name)`.
pub fn sample_init(
    seed: u64,
    name: &str,
    shape: &Shape,
    init: Init,
    device: &Device,
) -> Result<Tensor> {
    let n = shape.elem_count();
    let mut rng = ChaCha8Rng::seed_from_u64(name_seed(seed, name));
    let mut uniform = |lo: f64, up: f64| -> Vec<f32> {
        (0..n)
            .map(|_| (lo + (up - lo) * rng.random::<f64>()) as f32)
            .collect()
    };
    let values: Vec<f32> = match init {
        Init::Const(c) => vec![c as f32; n],
        Init::Uniform { lo, up } => uniform(lo, up),
        Init::Randn { mean, stdev } => normal(
            &mut ChaCha8Rng::seed_from_u64(name_seed(seed, name)),
            n,
            mean,
            stdev,
        ),
        Init::Kaiming {
            dist,
            fan,
            non_linearity,
        } => {
            let std = non_linearity.gain() / (fan.for_shape(shape).max(1) as f64).sqrt();
            match dist {
                NormalOrUniform::Uniform => uniform(-(3f64.sqrt()) * std, 3f64.sqrt() * std),
                NormalOrUniform::Normal => normal(
                    &mut ChaCha8Rng::seed_from_u64(name_seed(seed, name)),
                    n,
                    0.0,
                    std,
                ),
            }
        }
    };
    Tensor::from_vec(values, shape.clone(), device)
}

fn normal(rng: &mut ChaCha8Rng, n: usize, mean: f64, stdev: f64) -> Vec<f32> {
    (0..n)
        .map(|_| {
            // Box-Muller; u1 in (0, 1].
            let u1 = 1.0 - rng.random::<f64>();
            let u2 = rng.random::<f64>();
            (mean + stdev * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
        })
        .collect()
}

fn check_shape(name: &str, t: &Tensor, s: &Shape) -> Result<()> {
    if t.shape() != s {
        candle_core::bail!(
            "{name}: shape {:?} in the weights, the model expects {:?}",
            t.dims(),
            s.dims()
        );
    }
    Ok(())
}

impl SimpleBackend for SeededVarMap {
    fn get(&self, s: Shape, name: &str, h: Init, dtype: DType, dev: &Device) -> Result<Tensor> {
        if is_buffer(name) {
            if let Some(t) = self.initial.get(name) {
                check_shape(name, t, &s)?;
                return t.to_dtype(dtype)?.to_device(dev);
            }
        }
        let mut data = self
            .varmap
            .data()
            .lock()
            .map_err(|_| candle_core::Error::Msg("poisoned VarMap".into()))?;
        if let Some(v) = data.get(name) {
            check_shape(name, v.as_tensor(), &s)?;
            return Ok(self.serve(v.as_tensor()));
        }
        let t = match self.initial.get(name) {
            Some(t) => {
                check_shape(name, t, &s)?;
                t.to_dtype(dtype)?.to_device(dev)?
            }
            None => sample_init(self.seed, name, &s, h, dev)?.to_dtype(dtype)?,
        };
        let var = Var::from_tensor(&t)?;
        let out = self.serve(var.as_tensor());
        if !is_buffer(name) {
            data.insert(name.to_string(), var);
        }
        Ok(out)
    }

    fn get_unchecked(&self, name: &str, dtype: DType, dev: &Device) -> Result<Tensor> {
        if let Some(t) = self.initial.get(name) {
            return t.to_dtype(dtype)?.to_device(dev);
        }
        let data = self
            .varmap
            .data()
            .lock()
            .map_err(|_| candle_core::Error::Msg("poisoned VarMap".into()))?;
        match data.get(name) {
            Some(v) => Ok(self.serve(v.as_tensor())),
            None => candle_core::bail!("cannot find tensor {name}"),
        }
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.initial.contains_key(name)
            || self
                .varmap
                .data()
                .lock()
                .map(|d| d.contains_key(name))
                .unwrap_or(false)
    }
}

/// A `VarBuilder` that fills `varmap` with seeded variables (or the `initial` tensors).
pub fn seeded_var_builder(
    varmap: &VarMap,
    seed: u64,
    initial: HashMap<String, Tensor>,
    dtype: DType,
    device: &Device,
) -> VarBuilder<'static> {
    var_builder(varmap, seed, initial, false, dtype, device)
}

/// [`seeded_var_builder`] for inference: same variables in `varmap`, but the modules
/// get detached views, so forward passes build no backprop graph.
pub fn frozen_var_builder(
    varmap: &VarMap,
    seed: u64,
    initial: HashMap<String, Tensor>,
    dtype: DType,
    device: &Device,
) -> VarBuilder<'static> {
    var_builder(varmap, seed, initial, true, dtype, device)
}

fn var_builder(
    varmap: &VarMap,
    seed: u64,
    initial: HashMap<String, Tensor>,
    frozen: bool,
    dtype: DType,
    device: &Device,
) -> VarBuilder<'static> {
    let backend = SeededVarMap {
        varmap: varmap.clone(),
        seed,
        initial,
        frozen,
    };
    VarBuilder::from_backend(Box::new(backend), dtype, device.clone())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_values_any_order() {
        let dev = Device::Cpu;
        let (a, b) = (VarMap::new(), VarMap::new());
        let va = seeded_var_builder(&a, 7, HashMap::new(), DType::F32, &dev);
        let vb = seeded_var_builder(&b, 7, HashMap::new(), DType::F32, &dev);
        let init = Init::Uniform { lo: -1.0, up: 1.0 };
        let x1 = va.get_with_hints(5, "x", init).unwrap();
        let _y1 = va.get_with_hints(3, "y", init).unwrap();
        let _y2 = vb.get_with_hints(3, "y", init).unwrap();
        let x2 = vb.get_with_hints(5, "x", init).unwrap();
        assert_eq!(x1.to_vec1::<f32>().unwrap(), x2.to_vec1::<f32>().unwrap());
        let vc = seeded_var_builder(&VarMap::new(), 8, HashMap::new(), DType::F32, &dev);
        assert_ne!(
            x1.to_vec1::<f32>().unwrap(),
            vc.get_with_hints(5, "x", init)
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        );
        assert_eq!(parameter_count(&a), 8);
    }

    #[test]
    fn frozen_builder_serves_the_same_values_without_a_graph() {
        let dev = Device::Cpu;
        let (a, b) = (VarMap::new(), VarMap::new());
        let init = Init::Uniform { lo: -1.0, up: 1.0 };
        let w = seeded_var_builder(&a, 7, HashMap::new(), DType::F32, &dev)
            .get_with_hints(4, "w", init)
            .unwrap();
        let f = frozen_var_builder(&b, 7, HashMap::new(), DType::F32, &dev)
            .get_with_hints(4, "w", init)
            .unwrap();
        assert_eq!(w.to_vec1::<f32>().unwrap(), f.to_vec1::<f32>().unwrap());
        // The VarMap still holds a variable (saving, counting) ...
        assert_eq!(parameter_count(&b), 4);
        // ... but ops on the served tensor record nothing: no gradient reaches it.
        assert!(w.is_variable() && !f.is_variable());
        let grads = (f.sqr().unwrap().sum_all().unwrap()).backward().unwrap();
        assert!(grads.get(&f).is_none());
    }

    #[test]
    fn buffers_come_from_initial_and_are_not_vars() {
        let dev = Device::Cpu;
        let map = VarMap::new();
        let kp = Tensor::new(&[[1f32, 2., 3.]], &dev).unwrap();
        let initial = HashMap::from([("a.kernel_points".to_string(), kp)]);
        let vb = seeded_var_builder(&map, 0, initial, DType::F32, &dev);
        assert!(vb.contains_tensor("a.kernel_points"));
        let t = vb.get((1, 3), "a.kernel_points").unwrap();
        assert_eq!(t.to_vec2::<f32>().unwrap(), vec![vec![1., 2., 3.]]);
        assert!(vb.get((2, 3), "a.kernel_points").is_err());
        assert_eq!(parameter_count(&map), 0);
    }
}
