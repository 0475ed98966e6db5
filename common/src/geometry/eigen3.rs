//! The eigenvector of the smallest eigenvalue of a symmetric 3x3 matrix, closed form.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

/// Unit eigenvector of the smallest eigenvalue of the symmetric `a` (in `f64`), and
/// the eigenvalues in ascending order.
///
/// Uses the trigonometric solution of the characteristic cubic, then the best-
/// conditioned cross product of two rows of `a - lambda I`; falls back to nalgebra's
/// iterative solver when the smallest eigenvalue is (nearly) repeated.
pub(crate) fn smallest_eigenvector(a: &Matrix3<f64>) -> (Vector3<f64>, [f64; 3]) {
    let scale = a.amax();
    if scale <= 0.0 || !scale.is_finite() {
        return (Vector3::z(), [0.0; 3]);
    }
    let m = a / scale;
    let q = m.trace() / 3.0;
    let p1 = m[(0, 1)].powi(2) + m[(0, 2)].powi(2) + m[(1, 2)].powi(2);
    let p2 = (m[(0, 0)] - q).powi(2) + (m[(1, 1)] - q).powi(2) + (m[(2, 2)] - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if p < 1e-12 {
        return fallback(a);
    }
    let b = (m - Matrix3::identity() * q) / p;
    let r = (b.determinant() / 2.0).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    let l_max = q + 2.0 * p * phi.cos();
    let l_min = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
    let l_mid = 3.0 * q - l_max - l_min;
    let vals = [l_min * scale, l_mid * scale, l_max * scale];
    if (l_mid - l_min) < 1e-6 * (l_max - l_min).max(1e-300) {
        return (fallback(a).0, vals);
    }
    let s = m - Matrix3::identity() * l_min;
    let (r0, r1, r2) = (
        s.row(0).transpose(),
        s.row(1).transpose(),
        s.row(2).transpose(),
    );
    let cands = [r0.cross(&r1), r0.cross(&r2), r1.cross(&r2)];
    let best = cands
        .iter()
        .max_by(|x, y| x.norm_squared().total_cmp(&y.norm_squared()))
        .copied()
        .unwrap_or_else(Vector3::z);
    let n2 = best.norm_squared();
    if n2.is_nan() || n2 <= 1e-24 {
        return (fallback(a).0, vals);
    }
    (best / n2.sqrt(), vals)
}

fn fallback(a: &Matrix3<f64>) -> (Vector3<f64>, [f64; 3]) {
    let e = SymmetricEigen::new(*a);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| e.eigenvalues[i].total_cmp(&e.eigenvalues[j]));
    let v = e.eigenvectors.column(order[0]).into_owned();
    let vals = [
        e.eigenvalues[order[0]],
        e.eigenvalues[order[1]],
        e.eigenvalues[order[2]],
    ];
    let n = v.norm();
    if n > 0.0 {
        (v / n, vals)
    } else {
        (Vector3::z(), vals)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_a_known_rotated_diagonal() {
        // R diag(0.1, 2, 5) R^T: the smallest eigenvector is R e_x.
        let r = nalgebra::Rotation3::from_euler_angles(0.3, -0.7, 1.1).into_inner();
        let a = r * Matrix3::from_diagonal(&Vector3::new(0.1, 2.0, 5.0)) * r.transpose();
        let (v, vals) = smallest_eigenvector(&a);
        let want = r.column(0).into_owned();
        assert!(v.dot(&want).abs() > 1.0 - 1e-9, "{v} vs {want}");
        assert!(
            (vals[0] - 0.1).abs() < 1e-9
                && (vals[1] - 2.0).abs() < 1e-9
                && (vals[2] - 5.0).abs() < 1e-9
        );
    }

    #[test]
    fn degenerate_cases_stay_finite() {
        // Repeated smallest eigenvalue (a line): any unit vector orthogonal to it.
        let a = Matrix3::from_diagonal(&Vector3::new(0.0, 0.0, 1.0));
        let (v, _) = smallest_eigenvector(&a);
        assert!((v.norm() - 1.0).abs() < 1e-9 && v.z.abs() < 1e-9);
        let (z, _) = smallest_eigenvector(&Matrix3::zeros());
        assert_eq!(z, Vector3::z());
    }
}
