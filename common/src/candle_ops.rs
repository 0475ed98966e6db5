//! What the crates' candle custom ops share (feature `candle`): reading a contiguous f32
//! input, running a loop on candle's own CPU thread pool, and the checks their tests make
//! against candle's autograd and finite differences.

use std::sync::Mutex;

use candle_core::{CpuStorage, Layout, Result, Tensor, Var};

/// The f32 values of a contiguous input of custom op `op`, or an error naming the input.
pub fn contiguous_f32<'a>(
    s: &'a CpuStorage,
    l: &Layout,
    op: &str,
    what: &dyn std::fmt::Display,
) -> Result<&'a [f32]> {
    let data = s.as_slice::<f32>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!("{op}: {what} must be contiguous"),
    }
}

/// `f(k, chunk_k)` for the consecutive `len`-long chunks of `out`, on candle's CPU thread
/// pool. A custom op runs between candle ops, whose pool workers are still spinning for
/// the next one; a second pool (rayon) there competes with them for the cores (measured
/// on the backbone's GroupNorm: ~10 ms a forward on the real pair). `f` must not call
/// candle ops: the calling thread holds the pool while `f` runs (candle's own workers
/// would run them inline, the caller would wait for itself).
pub fn pool_chunks_mut<T: Send>(out: &mut [T], len: usize, f: impl Fn(usize, &mut [T]) + Sync) {
    let cells: Vec<Mutex<&mut [T]>> = out.chunks_mut(len.max(1)).map(Mutex::new).collect();
    candle_core::utils::barrier_pool().execute_chunked(cells.len(), |ks| {
        for k in ks {
            // Each chunk is taken by exactly one task: the lock is never contended.
            f(k, &mut cells[k].lock().unwrap());
        }
    });
}

/// `[f(0), .., f(n - 1)]` computed on candle's CPU thread pool (see [`pool_chunks_mut`];
/// the same rule for `f`).
pub fn pool_map<R: Send>(n: usize, f: impl Fn(usize) -> R + Sync) -> Vec<R> {
    let mut out: Vec<Option<R>> = (0..n).map(|_| None).collect();
    pool_chunks_mut(&mut out, 1, |i, slot| slot[0] = Some(f(i)));
    out.into_iter()
        .map(|r| r.expect("every item ran"))
        .collect()
}

/// Checks for the tests of custom ops.
pub mod check {
    use super::*;

    /// Fixed pseudo-random values in `(-a, a)`, none exactly zero for the `s` used (a
    /// failure must reproduce, so no unseeded RNG).
    pub fn values(len: usize, s: f32, a: f32) -> Vec<f32> {
        (0..len)
            .map(|e| (((e + 1) as f32 * s).sin() * 43758.5).fract() * a)
            .collect()
    }

    /// The bits of every element (row-major), for exact comparisons.
    pub fn bits(t: &Tensor) -> Vec<u32> {
        t.flatten_all()
            .and_then(|f| f.to_vec1::<f32>())
            .map(|v| v.iter().map(|x| x.to_bits()).collect())
            .expect("an f32 tensor")
    }

    /// `max |a - b|`.
    pub fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b)
            .and_then(|d| d.abs()?.max_all()?.to_scalar::<f32>())
            .expect("same shapes")
    }

    /// `ours` and `reference` (the same function of `vars`, two ways) agree in value to
    /// `value_tol` and in the gradient of `sum(out * weights)` with respect to every var to
    /// `grad_tol` relative to the gradient's size; `weights` weight every output
    /// differently (a plain sum has a zero gradient through a normalisation).
    pub fn same_values_and_gradients(
        what: &str,
        ours: &Tensor,
        reference: &Tensor,
        weights: &Tensor,
        vars: &[(&str, &Var)],
        value_tol: f32,
        grad_tol: f32,
    ) {
        let dv = max_abs_diff(ours, reference);
        assert!(dv < value_tol, "{what}: values differ by {dv}");
        let grads = |t: &Tensor| {
            (t * weights)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap()
        };
        let (g1, g2) = (grads(ours), grads(reference));
        for (name, v) in vars {
            let (a, r) = (g1.get(v).unwrap(), g2.get(v).unwrap());
            let size = r
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(size > 1e-3, "{what} {name}: degenerate gradient");
            let dg = max_abs_diff(a, r);
            assert!(
                dg < grad_tol * size.max(1.0),
                "{what} {name}: gradients differ by {dg} (size {size})"
            );
        }
    }

    /// The gradient of `f` at `x0` (shape `dims`) by autograd equals its central finite
    /// differences with step `h` to `tol`.
    pub fn gradient_matches_finite_differences(
        x0: &[f32],
        dims: &[usize],
        f: impl Fn(&Tensor) -> Tensor,
        h: f32,
        tol: f64,
    ) {
        let dev = candle_core::Device::Cpu;
        let loss = |x: Vec<f32>| -> f64 {
            let t = Tensor::from_vec(x, dims, &dev).unwrap();
            f(&t).to_scalar::<f32>().unwrap() as f64
        };
        let x = Var::from_vec(x0.to_vec(), dims, &dev).unwrap();
        let g = f(x.as_tensor()).backward().unwrap();
        let g = g
            .get(&x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        for i in 0..x0.len() {
            let (mut p, mut m) = (x0.to_vec(), x0.to_vec());
            p[i] += h;
            m[i] -= h;
            let fd = (loss(p) - loss(m)) / (2.0 * h as f64);
            assert!((fd - g[i] as f64).abs() < tol, "{i}: fd {fd} vs {}", g[i]);
        }
    }
}
