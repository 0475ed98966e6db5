//! The Darboux-frame pair features of FPFH (Open3D's `ComputePairFeatures`
//! conventions) and their histogram bins.

use std::f32::consts::{FRAC_PI_2, PI};

#[inline]
fn dot(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn cross(a: &[f32; 3], b: &[f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// `atan2(y, x)` to within 1e-5 rad (a minimax polynomial for `atan` on [0, 1]),
/// several times faster than `f32::atan2`; exact at the axes.
#[inline]
pub(crate) fn atan2_fast(y: f32, x: f32) -> f32 {
    let (ax, ay) = (x.abs(), y.abs());
    let (hi, lo) = if ay > ax { (ay, ax) } else { (ax, ay) };
    if hi == 0.0 {
        return 0.0;
    }
    let a = lo / hi;
    let s = a * a;
    let mut r = a
        * (0.999_977_26
            + s * (-0.332_623_47
                + s * (0.193_543_46
                    + s * (-0.116_432_87 + s * (0.052_653_32 + s * -0.011_721_2)))));
    if ay > ax {
        r = FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = PI - r;
    }
    if y.is_sign_negative() {
        -r
    } else {
        r
    }
}

/// The three FPFH angle features of the pair (p1, n1) -> (p2, n2):
/// `[theta = atan2(w.n2, u.n2) in [-pi, pi], alpha = v.n2 in [-1, 1], phi = u.d/|d| in [-1, 1]]`
/// with the Darboux frame `u` = the normal making the smaller angle with the line
/// `d` (the roles swap, and `d` flips, when n2 does), `v = d x u / |d x u|`, `w = u x v`.
/// Coincident points or `d` parallel to `u` give `[0, 0, 0]`, as Open3D.
///
/// Scale factors are folded where they cancel: `v` is left unnormalised inside
/// `atan2` (both arguments scaled by `|d x u|`), and `d` unnormalised inside `v`.
#[inline]
pub(crate) fn pair_features(
    p1: &[f32; 3],
    n1: &[f32; 3],
    p2: &[f32; 3],
    n2: &[f32; 3],
) -> [f32; 3] {
    let d = [p2[0] - p1[0], p2[1] - p1[1], p2[2] - p1[2]];
    let len = dot(&d, &d).sqrt();
    if len == 0.0 {
        return [0.0; 3];
    }
    let inv_len = 1.0 / len;
    let a1 = dot(n1, &d) * inv_len;
    let a2 = dot(n2, &d) * inv_len;
    // acos(|a1|) > acos(|a2|)  <=>  |a1| < |a2|; the swap also flips d, and
    // (-d) x n2 = n2 x d.
    let (u, other, phi, v) = if a1.abs() < a2.abs() {
        (n2, n1, -a2, cross(n2, &d))
    } else {
        (n1, n2, a1, cross(&d, n1))
    };
    let vn = dot(&v, &v).sqrt();
    if vn == 0.0 {
        return [0.0; 3];
    }
    let w = cross(u, &v);
    [
        atan2_fast(dot(&w, other), dot(u, other) * vn),
        dot(&v, other) / vn,
        phi,
    ]
}

/// Histogram bins (each in 0..11) of the three features, Open3D's binning:
/// `floor(11 (theta + pi) / 2 pi)`, `floor(11 (x + 1) / 2)`, clamped.
#[inline]
pub(crate) fn feature_bins(f: &[f32; 3]) -> [usize; 3] {
    // Truncation equals floor for x >= 0 and the clamp covers x < 0 (and NaN -> 0);
    // `f32::floor` is a libm call on baseline x86-64.
    let bin = |x: f32| (x.max(0.0) as usize).min(10);
    [
        bin(11.0 * (f[0] + PI) / (2.0 * PI)),
        bin(11.0 * (f[1] + 1.0) * 0.5),
        bin(11.0 * (f[2] + 1.0) * 0.5),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_atan2_matches_std() {
        let mut worst = 0f32;
        for i in 0..2000 {
            let t = i as f32 * 0.0031 - 3.1;
            for r in [1e-3f32, 0.7, 5.0] {
                let (y, x) = (r * t.sin(), r * t.cos());
                worst = worst.max((atan2_fast(y, x) - y.atan2(x)).abs());
            }
        }
        assert!(worst < 1e-5, "{worst}");
        assert_eq!(atan2_fast(0.0, 0.0), 0.0);
        assert_eq!(atan2_fast(1.0, 0.0), FRAC_PI_2);
        assert_eq!(atan2_fast(0.0, -1.0), PI);
    }

    #[test]
    fn hand_computed_pair() {
        // p1 at 0 with n1 = z, p2 = (1, 0, 0) with n2 = x: |n1.d| = 0 < |n2.d| = 1 so
        // the roles swap: u = n2 = x, d = (-1, 0, 0), phi = -1; v = d x u = 0 -> degenerate.
        assert_eq!(
            pair_features(
                &[0.0; 3],
                &[0.0, 0.0, 1.0],
                &[1.0, 0.0, 0.0],
                &[1.0, 0.0, 0.0]
            ),
            [0.0; 3]
        );
        // n1 = n2 = z, d = x: u = z, v = x cross z = -y, w = z cross -y = x;
        // theta = atan2(w.z, u.z) = 0, alpha = v.z = 0, phi = z.x = 0.
        let f = pair_features(
            &[0.0; 3],
            &[0.0, 0.0, 1.0],
            &[1.0, 0.0, 0.0],
            &[0.0, 0.0, 1.0],
        );
        assert_eq!(f, [0.0, 0.0, 0.0]);
        // n2 tilted towards +x by 90 deg about y, n1 = z, d = x + z (normalised 45 deg):
        // |n1.d| = |n2.d| -> no swap; v = d x z / |.| = -y; w = z x -y = x;
        // theta = atan2(x.x, z.x) = pi/2, alpha = -y.x = 0, phi = 1/sqrt 2.
        let f = pair_features(
            &[0.0; 3],
            &[0.0, 0.0, 1.0],
            &[1.0, 0.0, 1.0],
            &[1.0, 0.0, 0.0],
        );
        assert!(
            (f[0] - FRAC_PI_2).abs() < 1e-5
                && f[1].abs() < 1e-6
                && (f[2] - 0.5f32.sqrt()).abs() < 1e-6,
            "{f:?}"
        );
        assert_eq!(feature_bins(&f), [8, 5, 9]);
        assert_eq!(feature_bins(&[PI, 1.0, -1.0]), [10, 10, 0]);
        assert_eq!(feature_bins(&[0.0; 3]), [5, 5, 5]);
    }
}
