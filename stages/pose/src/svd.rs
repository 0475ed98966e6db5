//! Weighted SVD (Kabsch) in `f64`, exactly as docs/method.md §10:
//! normalise weights; `H = (src - c_s)^T W (tgt - c_t)`;
//! `R = V diag(1, 1, sign det(V U^T)) U^T`; `t = c_t - R c_s`.

use d3former_common::Transform;
use nalgebra::{Matrix3, Vector3, SVD};

use crate::error::PoseError;

/// `sigma_2 / sigma_1` of `H` at or below this is treated as collinear.
const COLLINEAR_RATIO: f64 = 1e-9;
/// `sigma_1` of `H` at or below this share of the point spread is treated as coincident.
const COINCIDENT_RATIO: f64 = 1e-12;

/// The rigid transform that best maps `src` onto `tgt` in the weighted least-squares sense.
///
/// # Shapes
/// `src`, `tgt`: `[n, 3]`, n >= 3; `weights`: `[n]` (finite, >= 0, not all zero) or `None`
/// for uniform weights. Returns `T_target_source` (4x4).
///
/// # Errors
/// Fewer than 3 points, lengths that differ, non-finite coordinates, negative / non-finite /
/// all-zero weights, and coincident or collinear points (checked on the singular values of
/// `H`). Never returns a NaN transform.
pub fn weighted_svd(
    src: &[[f32; 3]],
    tgt: &[[f32; 3]],
    weights: Option<&[f32]>,
) -> Result<Transform, PoseError> {
    let (r, t) = weighted_kabsch(src, tgt, weights)?;
    Ok(to_transform(&r, &t))
}

/// [`weighted_svd`] returning `(R, t)` separately.
pub(crate) fn weighted_kabsch(
    src: &[[f32; 3]],
    tgt: &[[f32; 3]],
    weights: Option<&[f32]>,
) -> Result<(Matrix3<f64>, Vector3<f64>), PoseError> {
    let n = src.len();
    validate(src, tgt, weights)?;
    let w_sum: f64 = match weights {
        Some(w) => w.iter().map(|&x| x as f64).sum(),
        None => n as f64,
    };
    if !w_sum.is_finite() || w_sum <= 0.0 {
        return Err(PoseError::ZeroWeights { count: n });
    }
    let weight = |i: usize| -> f64 { weights.map_or(1.0, |w| w[i] as f64) / w_sum };
    let v3 = |p: &[f32; 3]| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);

    let mut c_s = Vector3::zeros();
    let mut c_t = Vector3::zeros();
    for i in 0..n {
        let w = weight(i);
        c_s += v3(&src[i]) * w;
        c_t += v3(&tgt[i]) * w;
    }
    let mut h = Matrix3::zeros();
    let mut spread = 0.0;
    for i in 0..n {
        let w = weight(i);
        if w == 0.0 {
            continue;
        }
        let ds = v3(&src[i]) - c_s;
        let dt = v3(&tgt[i]) - c_t;
        h += (ds * w) * dt.transpose();
        spread += w * 0.5 * (ds.norm_squared() + dt.norm_squared());
    }
    let r = rotation_from_h(&h, spread)?;
    let t = c_t - r * c_s;
    Ok((r, t))
}

/// `R = V diag(1, 1, sign det(V U^T)) U^T` from the cross-covariance `H`, refusing
/// rank-deficient (collinear / coincident) configurations.
fn rotation_from_h(h: &Matrix3<f64>, spread: f64) -> Result<Matrix3<f64>, PoseError> {
    let degenerate = |s: [f64; 3]| PoseError::Degenerate { singular_values: s };
    // Sorted in descending order.
    let svd = SVD::try_new(*h, true, true, 1e-15, 200).ok_or(degenerate([f64::NAN; 3]))?;
    let s = [
        svd.singular_values[0],
        svd.singular_values[1],
        svd.singular_values[2],
    ];
    if !s.iter().all(|x| x.is_finite())
        || !spread.is_finite()
        || spread <= 0.0
        || s[0] <= COINCIDENT_RATIO * spread
        || s[1] <= COLLINEAR_RATIO * s[0]
    {
        return Err(degenerate(s));
    }
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(degenerate(s));
    };
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let r = v * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose();
    if r.iter().all(|x| x.is_finite()) {
        Ok(r)
    } else {
        Err(degenerate(s))
    }
}

fn validate(src: &[[f32; 3]], tgt: &[[f32; 3]], weights: Option<&[f32]>) -> Result<(), PoseError> {
    let n = src.len();
    if tgt.len() != n {
        return Err(PoseError::LengthMismatch {
            what: "src/tgt",
            len_a: n,
            len_b: tgt.len(),
        });
    }
    if let Some(w) = weights {
        if w.len() != n {
            return Err(PoseError::LengthMismatch {
                what: "src/weights",
                len_a: n,
                len_b: w.len(),
            });
        }
    }
    if n < 3 {
        return Err(PoseError::TooFewPoints {
            estimator: "svd",
            needed: 3,
            got: n,
        });
    }
    if let Some(index) = src.iter().position(|p| !p.iter().all(|x| x.is_finite())) {
        return Err(PoseError::NonFinitePoint { what: "src", index });
    }
    if let Some(index) = tgt.iter().position(|p| !p.iter().all(|x| x.is_finite())) {
        return Err(PoseError::NonFinitePoint { what: "tgt", index });
    }
    if let Some(w) = weights {
        if let Some(index) = w.iter().position(|x| !x.is_finite() || *x < 0.0) {
            return Err(PoseError::InvalidWeight {
                index,
                value: w[index],
            });
        }
        if w.iter().all(|&x| x == 0.0) {
            return Err(PoseError::ZeroWeights { count: n });
        }
    }
    Ok(())
}

/// `[R t; 0 1]` as a [`Transform`].
pub fn to_transform(r: &Matrix3<f64>, t: &Vector3<f64>) -> Transform {
    let mut m = Transform::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(t);
    m
}

#[cfg(test)]
mod tests;
