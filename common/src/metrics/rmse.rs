//! The 3DMatch registration error: the official toolbox's `computeTransformationErr`.
//!
//! `rmse2 = e^T Sigma e / Sigma[0, 0]` with `e = (t, q_xyz)` of `T_gt^-1 T_est`, where `q` is
//! the unit quaternion of that rotation with `w >= 0` (nibabel `mat2quat` in the Python
//! ports; MATLAB's `-dcm2quat(R)(2:4)` is the same vector). `Sigma` is the 6x6 block of
//! `gt.info`; a pair is registered when `rmse2 < 0.2^2`.
//!
//! `gt.info` holds `Sigma = sum_p A_p^T A_p` with `A_p = [I | -[p]x]` (the Jacobian of the
//! displacement `t + w x p` in `(t, w)`), see [`information_matrix`]. Because the toolbox
//! plugs `q_xyz ~ w / 2` into it, a pure rotation error counts a quarter of its mean
//! squared displacement: `rmse2 = sin^2(theta / 2) mean |a x p|^2` for angle `theta` about
//! unit axis `a` (exactly), while a pure translation `t` gives `|t|^2`.

use nalgebra::{Matrix3, Matrix6, Rotation3, UnitQuaternion, Vector3, Vector6};

use crate::Transform;

/// Registered when `rmse2` is below this (`0.2^2`, i.e. RMSE < 0.2 m).
pub const RMSE2_THRESHOLD: f64 = 0.2 * 0.2;

/// The unit quaternion `[w, x, y, z]` of a rotation matrix, with `w >= 0`.
pub fn relative_quaternion_wxyz(r: &Matrix3<f64>) -> [f64; 4] {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    let q = q.quaternion();
    let s = if q.w < 0.0 { -1.0 } else { 1.0 };
    [s * q.w, s * q.i, s * q.j, s * q.k]
}

/// `T^-1` of a rigid transform, `[R^T | -R^T t]`.
fn rigid_inverse(t: &Transform) -> Transform {
    let r_t = t.fixed_view::<3, 3>(0, 0).transpose();
    let tr = -(r_t * t.fixed_view::<3, 1>(0, 3));
    let mut m = Transform::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r_t);
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&tr);
    m
}

/// The squared-RMSE estimate of 3DMatch (see the module docs). `f64::INFINITY` (never
/// registered) when `info[0, 0] <= 0` or anything is non-finite.
pub fn rmse2(t_est: &Transform, t_gt: &Transform, info: &Matrix6<f64>) -> f64 {
    let delta = rigid_inverse(t_gt) * t_est;
    let r: Matrix3<f64> = delta.fixed_view::<3, 3>(0, 0).into_owned();
    if !info[(0, 0)].is_finite() || info[(0, 0)] <= 0.0 || !delta.iter().all(|x| x.is_finite()) {
        return f64::INFINITY;
    }
    let q = relative_quaternion_wxyz(&r);
    let e = Vector6::new(
        delta[(0, 3)],
        delta[(1, 3)],
        delta[(2, 3)],
        q[1],
        q[2],
        q[3],
    );
    let p = (e.transpose() * info * e)[(0, 0)] / info[(0, 0)];
    if p.is_finite() {
        p
    } else {
        f64::INFINITY
    }
}

/// `rmse2(t_est, t_gt, info) < 0.2^2`.
pub fn rmse2_registered(t_est: &Transform, t_gt: &Transform, info: &Matrix6<f64>) -> bool {
    rmse2(t_est, t_gt, info) < RMSE2_THRESHOLD
}

/// `Sigma = sum_p A_p^T A_p`, `A_p = [I | -[p]x]`: the information matrix `gt.info` holds,
/// from points `p` in the frame `T_gt^-1 T_est` acts on. `Sigma[0, 0]` is the point count.
///
/// # Shapes
/// `points`: `[n, 3]`.
pub fn information_matrix(points: &[[f32; 3]]) -> Matrix6<f64> {
    let mut info = Matrix6::zeros();
    for p in points {
        let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
        #[rustfmt::skip]
        let a = nalgebra::Matrix3x6::new(
            1.0, 0.0, 0.0, 0.0, z, -y,
            0.0, 1.0, 0.0, -z, 0.0, x,
            0.0, 0.0, 1.0, y, -x, 0.0,
        );
        info += a.transpose() * a;
    }
    info
}

/// `gt.info` re-expressed for the points `p' = M p` of a frame moved by the rigid motion
/// `m`: exactly [`information_matrix`] of the moved points, from the moments `Sigma` holds
/// (count, sum, second moments) without the points themselves.
///
/// The RotatedMatch protocol turns a pair's source, which moves the frame the 3DMatch error
/// is measured in; this keeps the benchmark's RMSE about the same points.
pub fn transform_information(info: &Matrix6<f64>, m: &Transform) -> Matrix6<f64> {
    let n = info[(0, 0)];
    let b = info.fixed_view::<3, 3>(0, 3);
    // Top-right block = -[s]x with s = sum p.
    let s = Vector3::new(-b[(2, 1)], -b[(0, 2)], -b[(1, 0)]);
    let c = info.fixed_view::<3, 3>(3, 3).into_owned();
    // Bottom-right block = q I - S with q = sum |p|^2, S = sum p p^T.
    let q = c.trace() / 2.0;
    let second = Matrix3::identity() * q - c;
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let t: Vector3<f64> = m.fixed_view::<3, 1>(0, 3).into_owned();
    let rs = r * s;
    let s2 = rs + t * n;
    let second2 = r * second * r.transpose()
        + rs * t.transpose()
        + t * rs.transpose()
        + t * t.transpose() * n;
    let q2 = second2.trace();
    let mut out = Matrix6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(Matrix3::identity() * n));
    let skew = s2.cross_matrix();
    out.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-skew));
    out.fixed_view_mut::<3, 3>(3, 0).copy_from(&skew);
    out.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&(Matrix3::identity() * q2 - second2));
    out
}

#[cfg(test)]
mod tests;
