//! Structure-of-arrays correspondences and the `f32` residual loops that score hypotheses.

use nalgebra::{Matrix3, Vector3};

/// A rigid motion in `f32` for scoring: row-major `r` and `t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Motion32 {
    pub r: [f32; 9],
    pub t: [f32; 3],
}

impl Motion32 {
    pub fn new(r: &Matrix3<f64>, t: &Vector3<f64>) -> Self {
        let mut m = [0.0f32; 9];
        for i in 0..3 {
            for j in 0..3 {
                m[3 * i + j] = r[(i, j)] as f32;
            }
        }
        Self {
            r: m,
            t: [t.x as f32, t.y as f32, t.z as f32],
        }
    }

    /// `|R s + t - q|^2`.
    #[inline]
    pub fn residual2(&self, s: &[f32; 3], q: &[f32; 3]) -> f32 {
        let r = &self.r;
        let dx = r[0] * s[0] + r[1] * s[1] + r[2] * s[2] + self.t[0] - q[0];
        let dy = r[3] * s[0] + r[4] * s[1] + r[5] * s[2] + self.t[1] - q[1];
        let dz = r[6] * s[0] + r[7] * s[1] + r[8] * s[2] + self.t[2] - q[2];
        dx * dx + dy * dy + dz * dz
    }
}

/// Correspondences as six coordinate columns, so that residual loops vectorise.
///
/// # Shapes
/// every column `[n]`.
#[derive(Clone, Debug, Default)]
pub(crate) struct Soa {
    pub s: [Vec<f32>; 3],
    pub t: [Vec<f32>; 3],
}

impl Soa {
    pub fn new(src: &[[f32; 3]], tgt: &[[f32; 3]]) -> Self {
        let col = |v: &[[f32; 3]], a: usize| v.iter().map(|p| p[a]).collect::<Vec<f32>>();
        Self {
            s: [col(src, 0), col(src, 1), col(src, 2)],
            t: [col(tgt, 0), col(tgt, 1), col(tgt, 2)],
        }
    }

    pub fn len(&self) -> usize {
        self.s[0].len()
    }

    /// Number of `i` in `range` with `|R s_i + t - t_i|^2 < thr2`.
    #[inline]
    pub fn count_range(&self, m: &Motion32, thr2: f32, lo: usize, hi: usize) -> usize {
        let (sx, sy, sz) = (&self.s[0][lo..hi], &self.s[1][lo..hi], &self.s[2][lo..hi]);
        let (tx, ty, tz) = (&self.t[0][lo..hi], &self.t[1][lo..hi], &self.t[2][lo..hi]);
        let r = &m.r;
        let mut count = 0u32;
        for i in 0..sx.len() {
            let dx = r[0] * sx[i] + r[1] * sy[i] + r[2] * sz[i] + m.t[0] - tx[i];
            let dy = r[3] * sx[i] + r[4] * sy[i] + r[5] * sz[i] + m.t[1] - ty[i];
            let dz = r[6] * sx[i] + r[7] * sy[i] + r[8] * sz[i] + m.t[2] - tz[i];
            count += ((dx * dx + dy * dy + dz * dz) < thr2) as u32;
        }
        count as usize
    }

    /// Inlier count over all correspondences, giving up (returning `None`) as soon as it
    /// can no longer reach `at_least`. Blocks of `block` correspondences between checks.
    pub fn count_bounded(&self, m: &Motion32, thr2: f32, at_least: usize) -> Option<usize> {
        const BLOCK: usize = 512;
        let n = self.len();
        let mut count = 0;
        let mut lo = 0;
        while lo < n {
            let hi = (lo + BLOCK).min(n);
            count += self.count_range(m, thr2, lo, hi);
            if count + (n - hi) < at_least {
                return None;
            }
            lo = hi;
        }
        Some(count)
    }

    /// Squared residuals `|R s_i + t - t_i|^2` of every correspondence, in `f64`.
    ///
    /// # Shapes
    /// returns `[n]`.
    pub fn residuals2(&self, r: &Matrix3<f64>, t: &Vector3<f64>) -> Vec<f64> {
        (0..self.len())
            .map(|i| {
                let s = Vector3::new(
                    self.s[0][i] as f64,
                    self.s[1][i] as f64,
                    self.s[2][i] as f64,
                );
                let q = Vector3::new(
                    self.t[0][i] as f64,
                    self.t[1][i] as f64,
                    self.t[2][i] as f64,
                );
                (r * s + t - q).norm_squared()
            })
            .collect()
    }
}

/// `(inlier count, RMSE over inliers)` for squared residuals and a threshold.
pub(crate) fn inlier_stats(res2: &[f64], threshold_m: f64) -> (usize, f64) {
    let thr2 = threshold_m * threshold_m;
    let (n, sum) = res2
        .iter()
        .filter(|&&r| r < thr2)
        .fold((0usize, 0.0f64), |(n, s), &r| (n + 1, s + r));
    let rmse = if n > 0 { (sum / n as f64).sqrt() } else { 0.0 };
    (n, rmse)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_match_f64_residuals() {
        let src = [[0.0; 3], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 3.0]];
        // Identity rotation, translation (0.1, 0, 0): residuals 0.1, 0.1, 0.1, then 1.0 off.
        let mut tgt = src.map(|[x, y, z]| [x + 0.1, y, z]);
        tgt[3][1] += 1.0;
        let soa = Soa::new(&src, &tgt);
        let m = Motion32::new(&Matrix3::identity(), &Vector3::zeros());
        assert_eq!(soa.count_range(&m, 0.2 * 0.2, 0, 4), 3);
        assert_eq!(soa.count_range(&m, 0.05 * 0.05, 0, 4), 0);
        assert_eq!(soa.count_bounded(&m, 0.04, 3), Some(3));
        assert_eq!(soa.count_bounded(&m, 0.04, 4), None);
        let res2 = soa.residuals2(&Matrix3::identity(), &Vector3::zeros());
        let (n, rmse) = inlier_stats(&res2, 0.2);
        assert_eq!(n, 3);
        assert!((rmse - 0.1).abs() < 1e-6);
    }
}
