//! Embedding indices of the geometric structure embedding (docs/method.md §8).
//!
//! Distance index `rho_ij = |p_i - p_j| / sigma_d`; angle index
//! `theta_ij^m = angle(x_m - p_i, p_j - p_i) / sigma_a` (degrees), `x_m` the `k`
//! nearest other superpoints of `p_i`, the angle as `atan2(|a x b|, a . b)`.
//! Computed in plain `f32` on the CPU (no gradients flow through points).

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use d3former_common::candle_ops::pool_map;

/// Distance and angle indices of one cloud's superpoints.
///
/// # Shapes
/// `rho`: `[n, n]`; `theta`: `[n, n, k]` (row-major).
#[derive(Clone, Debug, PartialEq)]
pub struct GeoIndices {
    pub n: usize,
    pub k: usize,
    pub rho: Vec<f32>,
    pub theta: Vec<f32>,
}

impl GeoIndices {
    /// Largest distance index (0 for empty clouds).
    pub fn rho_max(&self) -> f32 {
        self.rho.iter().fold(0.0f32, |a, &b| a.max(b))
    }
}

#[inline]
fn sub(a: &[f32; 3], b: &[f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// The `k` nearest other points of `points[i]`, ties by lower index. With fewer
/// than `k` other points the list repeats cyclically; with none it is `[i; k]`
/// (a zero reference vector, angle 0, as `atan2(0, 0) = 0`).
fn knn_others(points: &[[f32; 3]], i: usize, k: usize) -> Vec<usize> {
    let mut others: Vec<(f32, usize)> = points
        .iter()
        .enumerate()
        .filter(|&(j, _)| j != i)
        .map(|(j, p)| {
            let d = sub(p, &points[i]);
            (d[0] * d[0] + d[1] * d[1] + d[2] * d[2], j)
        })
        .collect();
    if others.is_empty() {
        return vec![i; k];
    }
    let take = k.min(others.len());
    others.select_nth_unstable_by(take - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    others.truncate(take);
    others.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    (0..k).map(|m| others[m % take].1).collect()
}

/// Computes the indices for one cloud.
///
/// # Shapes
/// `points`: `[n, 3]` -> `rho [n, n]`, `theta [n, n, k]`.
pub fn geo_indices(points: &[[f32; 3]], sigma_d: f32, sigma_a_deg: f32, k: usize) -> GeoIndices {
    let n = points.len();
    let factor_a = 180.0 / (sigma_a_deg * std::f32::consts::PI);
    let rows: Vec<(Vec<f32>, Vec<f32>)> = pool_map(n, |i| {
        let refs: Vec<[f32; 3]> = knn_others(points, i, k)
            .iter()
            .map(|&m| sub(&points[m], &points[i]))
            .collect();
        let mut rho = Vec::with_capacity(n);
        let mut theta = Vec::with_capacity(n * k);
        for pj in points {
            let b = sub(pj, &points[i]);
            rho.push((b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt() / sigma_d);
            for a in &refs {
                let c = [
                    a[1] * b[2] - a[2] * b[1],
                    a[2] * b[0] - a[0] * b[2],
                    a[0] * b[1] - a[1] * b[0],
                ];
                let sin = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
                let cos = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
                theta.push(sin.atan2(cos) * factor_a);
            }
        }
        (rho, theta)
    });
    let mut out = GeoIndices {
        n,
        k,
        rho: Vec::with_capacity(n * n),
        theta: Vec::with_capacity(n * n * k),
    };
    for (r, t) in rows {
        out.rho.extend(r);
        out.theta.extend(t);
    }
    out
}

/// How many clouds' indices [`geo_indices_shared`] keeps: two serve a stream of
/// consecutive pairs (each pair shares a cloud with the one before). At most
/// `2 x 4 n^2` floats (16 MB at the 1024-superpoint budget).
const RECENT: usize = 2;

/// A cloud's indices with the inputs they were computed from (points compared by bits).
struct Recent {
    points: Vec<[u32; 3]>,
    params: (u32, u32, usize),
    indices: Arc<GeoIndices>,
}

/// The indices of the last `capacity` clouds, looked up by the exact bits of their inputs.
struct RecentIndices {
    slots: Mutex<VecDeque<Recent>>,
    capacity: usize,
}

impl RecentIndices {
    const fn new(capacity: usize) -> Self {
        Self {
            slots: Mutex::new(VecDeque::new()),
            capacity,
        }
    }

    fn slots(&self) -> std::sync::MutexGuard<'_, VecDeque<Recent>> {
        self.slots.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn get(
        &self,
        points: &[[f32; 3]],
        sigma_d: f32,
        sigma_a_deg: f32,
        k: usize,
    ) -> Arc<GeoIndices> {
        let bits: Vec<[u32; 3]> = points.iter().map(|p| p.map(f32::to_bits)).collect();
        let params = (sigma_d.to_bits(), sigma_a_deg.to_bits(), k);
        if let Some(hit) = self
            .slots()
            .iter()
            .find(|r| r.params == params && r.points == bits)
        {
            return hit.indices.clone();
        }
        // Computed outside the lock: other callers are not held up meanwhile.
        let indices = Arc::new(geo_indices(points, sigma_d, sigma_a_deg, k));
        let mut slots = self.slots();
        if slots.len() >= self.capacity {
            slots.pop_front();
        }
        if self.capacity > 0 {
            slots.push_back(Recent {
                points: bits,
                params,
                indices: indices.clone(),
            });
        }
        indices
    }
}

static RECENT_CLOUDS: RecentIndices = RecentIndices::new(RECENT);

/// [`geo_indices`], shared: a stream registers each cloud with the one before and the one
/// after it, so the indices of the last two clouds (keyed by the exact bits of the points
/// and parameters) are kept and handed out again instead of being recomputed (the `n^2 k`
/// angles are most of FEDL's `geometry` step, ~8 ms a cloud on the real 3DMatch pair).
/// The same inputs give the same indices either way: a pure function, looked up by
/// value.
pub fn geo_indices_shared(
    points: &[[f32; 3]],
    sigma_d: f32,
    sigma_a_deg: f32,
    k: usize,
) -> Arc<GeoIndices> {
    RECENT_CLOUDS.get(points, sigma_d, sigma_a_deg, k)
}

/// Forgets the indices [`geo_indices_shared`] keeps, so that the next call of every cloud
/// computes them (`d3former bench model` times each run from scratch).
pub fn forget_shared_indices() {
    RECENT_CLOUDS.slots().clear();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn right_angle_and_distances() {
        // p0 at the origin, nearest neighbour p1 on x; p2 on y makes 90 degrees.
        let pts = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]];
        let g = geo_indices(&pts, 0.5, 15.0, 1);
        assert_eq!(g.rho[1], 2.0); // |p0 - p1| / 0.5
        assert_eq!(g.rho[2], 4.0);
        assert!((g.theta[2] - 6.0).abs() < 1e-5); // 90 deg / 15
        assert!(g.theta[1].abs() < 1e-6); // p1 along its own reference
        assert_eq!(g.theta[0], 0.0); // j == i: zero vector
                                     // p2's nearest is p0 (distance 2 < sqrt 5); angle(p0 - p2, p1 - p2).
        let a = [0.0f32, -2.0, 0.0];
        let b = [1.0f32, -2.0, 0.0];
        let want = ((a[0] * b[0] + a[1] * b[1]) / (2.0 * 5f32.sqrt()))
            .acos()
            .to_degrees()
            / 15.0;
        assert!((g.theta[2 * 3 + 1] - want).abs() < 1e-4);
    }

    #[test]
    fn few_points_repeat_neighbours() {
        assert_eq!(
            knn_others(&[[0.0; 3], [1.0, 0.0, 0.0]], 0, 3),
            vec![1, 1, 1]
        );
        assert_eq!(knn_others(&[[0.0; 3]], 0, 2), vec![0, 0]);
        let g = geo_indices(&[[0.0; 3]], 0.2, 15.0, 3);
        assert_eq!(g.theta, vec![0.0; 3]);
    }

    #[test]
    fn shared_indices_equal_fresh_ones_and_are_reused_for_the_same_cloud() {
        // A cache of its own: the process-wide one is shared with the other tests' threads.
        let recent = RecentIndices::new(2);
        let pts: Vec<[f32; 3]> = (0..9)
            .map(|i| {
                let t = i as f32;
                [(t * 0.7).sin(), (t * 1.3).cos(), t * 0.1]
            })
            .collect();
        let a = recent.get(&pts, 0.2, 15.0, 3);
        assert_eq!(*a, geo_indices(&pts, 0.2, 15.0, 3));
        // The same cloud again: the same indices, not recomputed.
        assert!(Arc::ptr_eq(&a, &recent.get(&pts, 0.2, 15.0, 3)));
        // Another parameter, or a point moved by one ulp: computed anew.
        let b = recent.get(&pts, 0.25, 15.0, 3);
        assert!(!Arc::ptr_eq(&a, &b));
        assert_eq!(*b, geo_indices(&pts, 0.25, 15.0, 3));
        let mut moved = pts.clone();
        moved[4][1] = f32::from_bits(moved[4][1].to_bits() + 1);
        let c = recent.get(&moved, 0.2, 15.0, 3);
        assert!(!Arc::ptr_eq(&a, &c));
        assert_eq!(*c, geo_indices(&moved, 0.2, 15.0, 3));
        // Two slots: the first cloud has been pushed out by the two after it.
        assert!(!Arc::ptr_eq(&a, &recent.get(&pts, 0.2, 15.0, 3)));
        // The process-wide cache gives the same values.
        assert_eq!(*geo_indices_shared(&pts, 0.2, 15.0, 3), *a);
    }
}
