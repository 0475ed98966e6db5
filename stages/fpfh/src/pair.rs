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

/// The bins of [`pair_features`] then [`feature_bins`] for one point and up to eight
/// neighbours at once, lane by lane the same operations in the same order (AVX2 without
/// FMA; the branches become blends), so the same bins as the scalar path on any input
/// (test `the_eight_lane_bins_are_the_scalar_bins`).
#[cfg(target_arch = "x86_64")]
pub(crate) mod x86 {
    use std::arch::x86_64::*;
    use std::f32::consts::{FRAC_PI_2, PI};

    /// Three coordinates of eight points (structure of arrays).
    pub(crate) type Lanes3 = [[f32; 8]; 3];

    #[inline]
    #[target_feature(enable = "avx2")]
    fn v3(a: &Lanes3) -> [__m256; 3] {
        // SAFETY: each row holds 8 f32; the loads are unaligned.
        unsafe {
            [
                _mm256_loadu_ps(a[0].as_ptr()),
                _mm256_loadu_ps(a[1].as_ptr()),
                _mm256_loadu_ps(a[2].as_ptr()),
            ]
        }
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    fn splat3(a: &[f32; 3]) -> [__m256; 3] {
        [
            _mm256_set1_ps(a[0]),
            _mm256_set1_ps(a[1]),
            _mm256_set1_ps(a[2]),
        ]
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    fn dot(a: &[__m256; 3], b: &[__m256; 3]) -> __m256 {
        _mm256_add_ps(
            _mm256_add_ps(_mm256_mul_ps(a[0], b[0]), _mm256_mul_ps(a[1], b[1])),
            _mm256_mul_ps(a[2], b[2]),
        )
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    fn cross(a: &[__m256; 3], b: &[__m256; 3]) -> [__m256; 3] {
        [
            _mm256_sub_ps(_mm256_mul_ps(a[1], b[2]), _mm256_mul_ps(a[2], b[1])),
            _mm256_sub_ps(_mm256_mul_ps(a[2], b[0]), _mm256_mul_ps(a[0], b[2])),
            _mm256_sub_ps(_mm256_mul_ps(a[0], b[1]), _mm256_mul_ps(a[1], b[0])),
        ]
    }

    /// `if m { a } else { b }` per lane.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn select(m: __m256, a: __m256, b: __m256) -> __m256 {
        _mm256_blendv_ps(b, a, m)
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    fn select3(m: __m256, a: &[__m256; 3], b: &[__m256; 3]) -> [__m256; 3] {
        [
            select(m, a[0], b[0]),
            select(m, a[1], b[1]),
            select(m, a[2], b[2]),
        ]
    }

    /// [`super::atan2_fast`] per lane.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn atan2_fast(y: __m256, x: __m256) -> __m256 {
        let sign = _mm256_set1_ps(-0.0);
        let zero = _mm256_setzero_ps();
        let (ax, ay) = (_mm256_andnot_ps(sign, x), _mm256_andnot_ps(sign, y));
        let steep = _mm256_cmp_ps::<_CMP_GT_OQ>(ay, ax);
        let (hi, lo) = (select(steep, ay, ax), select(steep, ax, ay));
        let a = _mm256_div_ps(lo, hi);
        let s = _mm256_mul_ps(a, a);
        let c = |v: f32| _mm256_set1_ps(v);
        let mut p = _mm256_add_ps(c(0.052_653_32), _mm256_mul_ps(s, c(-0.011_721_2)));
        p = _mm256_add_ps(c(-0.116_432_87), _mm256_mul_ps(s, p));
        p = _mm256_add_ps(c(0.193_543_46), _mm256_mul_ps(s, p));
        p = _mm256_add_ps(c(-0.332_623_47), _mm256_mul_ps(s, p));
        p = _mm256_add_ps(c(0.999_977_26), _mm256_mul_ps(s, p));
        let mut r = _mm256_mul_ps(a, p);
        r = select(steep, _mm256_sub_ps(c(FRAC_PI_2), r), r);
        r = select(
            _mm256_cmp_ps::<_CMP_LT_OQ>(x, zero),
            _mm256_sub_ps(c(PI), r),
            r,
        );
        r = _mm256_xor_ps(r, _mm256_and_ps(y, sign));
        select(_mm256_cmp_ps::<_CMP_EQ_OQ>(hi, zero), zero, r)
    }

    /// [`super::feature_bins`]' `bin` per lane.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn bin(x: __m256) -> [i32; 8] {
        let clamped = _mm256_min_ps(_mm256_max_ps(x, _mm256_setzero_ps()), _mm256_set1_ps(10.0));
        let mut out = [0i32; 8];
        // SAFETY: `out` holds 8 i32; the store is unaligned.
        unsafe { _mm256_storeu_si256(out.as_mut_ptr().cast(), _mm256_cvttps_epi32(clamped)) };
        out
    }

    /// The bins `[theta, alpha, phi]` of the pairs `(p1, n1) -> (p2[l], n2[l])`.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub(crate) unsafe fn bins8(
        p1: &[f32; 3],
        n1: &[f32; 3],
        p2: &Lanes3,
        n2: &Lanes3,
    ) -> [[i32; 8]; 3] {
        let zero = _mm256_setzero_ps();
        let sign = _mm256_set1_ps(-0.0);
        let (p1, n1v, p2, n2) = (splat3(p1), splat3(n1), v3(p2), v3(n2));
        let d = [
            _mm256_sub_ps(p2[0], p1[0]),
            _mm256_sub_ps(p2[1], p1[1]),
            _mm256_sub_ps(p2[2], p1[2]),
        ];
        let len = _mm256_sqrt_ps(dot(&d, &d));
        let inv_len = _mm256_div_ps(_mm256_set1_ps(1.0), len);
        let a1 = _mm256_mul_ps(dot(&n1v, &d), inv_len);
        let a2 = _mm256_mul_ps(dot(&n2, &d), inv_len);
        let swap =
            _mm256_cmp_ps::<_CMP_LT_OQ>(_mm256_andnot_ps(sign, a1), _mm256_andnot_ps(sign, a2));
        let u = select3(swap, &n2, &n1v);
        let other = select3(swap, &n1v, &n2);
        let phi = select(swap, _mm256_xor_ps(a2, sign), a1);
        let v = select3(swap, &cross(&n2, &d), &cross(&d, &n1v));
        let vn = _mm256_sqrt_ps(dot(&v, &v));
        let w = cross(&u, &v);
        let theta = atan2_fast(dot(&w, &other), _mm256_mul_ps(dot(&u, &other), vn));
        let alpha = _mm256_div_ps(dot(&v, &other), vn);
        // Coincident points or `d` parallel to `u`: all three features 0.
        let degenerate = _mm256_or_ps(
            _mm256_cmp_ps::<_CMP_EQ_OQ>(len, zero),
            _mm256_cmp_ps::<_CMP_EQ_OQ>(vn, zero),
        );
        let f = [theta, alpha, phi].map(|x| select(degenerate, zero, x));
        let (eleven, one, half) = (
            _mm256_set1_ps(11.0),
            _mm256_set1_ps(1.0),
            _mm256_set1_ps(0.5),
        );
        [
            bin(_mm256_div_ps(
                _mm256_mul_ps(eleven, _mm256_add_ps(f[0], _mm256_set1_ps(PI))),
                _mm256_set1_ps(2.0 * PI),
            )),
            bin(_mm256_mul_ps(
                _mm256_mul_ps(eleven, _mm256_add_ps(f[1], one)),
                half,
            )),
            bin(_mm256_mul_ps(
                _mm256_mul_ps(eleven, _mm256_add_ps(f[2], one)),
                half,
            )),
        ]
    }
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

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_eight_lane_bins_are_the_scalar_bins() {
        use rand::{Rng, SeedableRng};
        if !std::arch::is_x86_feature_detected!("avx2") {
            return;
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        let unit = |rng: &mut rand_chacha::ChaCha8Rng| {
            let v: [f32; 3] = std::array::from_fn(|_| rng.random_range(-1.0f32..1.0));
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-6);
            v.map(|x| x / n)
        };
        // Random pairs, plus the special cases: coincident points, d parallel to a normal,
        // equal |n.d| on both sides, axis-aligned normals with signed zeros, x < 0 / y < 0
        // in the arctangent and |y| = |x|.
        type Case = ([f32; 3], [f32; 3], [f32; 3], [f32; 3]); // p1, n1, p2, n2
        let mut cases: Vec<Case> = (0..4000)
            .map(|_| {
                let p1: [f32; 3] = std::array::from_fn(|_| rng.random_range(-0.2f32..0.2));
                let p2: [f32; 3] = std::array::from_fn(|_| rng.random_range(-0.2f32..0.2));
                (p1, unit(&mut rng), p2, unit(&mut rng))
            })
            .collect();
        let z = [0.0, 0.0, 1.0];
        let specials = [
            ([0.0; 3], z, [0.0; 3], z),
            ([0.1, 0.2, 0.3], z, [0.1, 0.2, 0.3], [1.0, 0.0, 0.0]),
            ([0.0; 3], z, [0.0, 0.0, 0.5], [1.0, 0.0, 0.0]),
            ([0.0; 3], z, [1.0, 0.0, 1.0], [1.0, 0.0, 0.0]),
            (
                [0.0; 3],
                [0.0, -0.0, 1.0],
                [1.0, 0.0, 0.0],
                [-0.0, 0.0, 1.0],
            ),
            (
                [0.0; 3],
                [0.0, 1.0, 0.0],
                [-1.0, -1.0, 0.0],
                [0.0, -1.0, 0.0],
            ),
            ([0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, -1.0]),
            (
                [0.0; 3],
                z,
                [1.0, 1.0, 0.0],
                [0.5f32.sqrt(), -(0.5f32.sqrt()), 0.0],
            ),
        ];
        for (k, c) in specials.iter().enumerate() {
            cases.insert(k * 37, *c);
        }
        for (k, group) in cases.chunks(8).enumerate() {
            // One query point per group: take the first case's (p1, n1) for all lanes,
            // and also each case's own as the query (lane 0 of its own group).
            for q in [group[0], group[group.len() - 1]] {
                let (mut p2, mut n2) = ([[0f32; 8]; 3], [[0f32; 8]; 3]);
                for (l, c) in group.iter().enumerate() {
                    for a in 0..3 {
                        p2[a][l] = c.2[a];
                        n2[a][l] = c.3[a];
                    }
                }
                // SAFETY: AVX2 checked above.
                let b = unsafe { x86::bins8(&q.0, &q.1, &p2, &n2) };
                for (l, c) in group.iter().enumerate() {
                    let want = feature_bins(&pair_features(&q.0, &q.1, &c.2, &c.3));
                    let got = [0, 1, 2].map(|f| b[f][l] as usize);
                    assert_eq!(got, want, "group {k} lane {l}: {q:?} -> {c:?}");
                }
            }
        }
    }
}
