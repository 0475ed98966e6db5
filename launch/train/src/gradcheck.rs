//! Finite-difference gradient checks for the losses (tests only).

use candle_core::{DType, Device, Result, Shape, Tensor, Var};

/// A trainable `f64` variable with the given values.
pub fn var_f64<S: Into<Shape>>(values: &[f64], shape: S) -> Var {
    Var::from_tensor(&Tensor::from_vec(values.to_vec(), shape, &Device::Cpu).unwrap()).unwrap()
}

/// Checks `d f / d v` from autograd against central differences with step `h` for
/// every element of every variable; panics with the worst element above `tol`
/// (absolute, or relative for large gradients).
pub fn check_gradient(vars: &[&Var], f: impl Fn(&[&Tensor]) -> Result<Tensor>, h: f64, tol: f64) {
    let base: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
    let refs: Vec<&Tensor> = base.iter().collect();
    let loss = f(&refs).unwrap();
    assert_eq!(loss.dtype(), DType::F64);
    let grads = loss.backward().unwrap();
    for (vi, var) in vars.iter().enumerate() {
        let analytic: Vec<f64> = match grads.get(var.as_tensor()) {
            Some(g) => g.flatten_all().unwrap().to_vec1().unwrap(),
            None => vec![0.0; var.elem_count()],
        };
        let flat: Vec<f64> = var.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
        for k in 0..flat.len() {
            let eval = |delta: f64| -> f64 {
                let mut p = flat.clone();
                p[k] += delta;
                let t = Tensor::from_vec(p, var.shape(), &Device::Cpu).unwrap();
                let mut inputs: Vec<Tensor> = base.clone();
                inputs[vi] = t;
                let r: Vec<&Tensor> = inputs.iter().collect();
                f(&r).unwrap().to_scalar::<f64>().unwrap()
            };
            let numeric = (eval(h) - eval(-h)) / (2.0 * h);
            let err = (numeric - analytic[k]).abs() / analytic[k].abs().max(1.0);
            assert!(
                err < tol,
                "var {vi} element {k}: autograd {} vs finite difference {numeric}",
                analytic[k]
            );
        }
    }
    // A check that cannot fail is no check: some gradient must be non-zero.
    let any = vars.iter().any(|v| {
        grads
            .get(v.as_tensor())
            .map(|g| {
                g.abs()
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .to_scalar::<f64>()
                    .unwrap()
                    > 0.0
            })
            .unwrap_or(false)
    });
    assert!(any, "all gradients are zero");
}
