//! Tiling a registration pair: `k` copies side by side, so that the scene and the work
//! grow k-fold while the ground-truth transform stays the same.

use d3former_common::{PointCloud, Transform};

/// How large a tiled pair is made.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tiling {
    /// `k` whole copies of each cloud.
    Copies(usize),
    /// `total` points in all (source + target): `ceil(total / (n_s + n_t))` copies, each
    /// cloud then cut to its share of `total` (the last copy partly).
    Points(usize),
}

/// Copies of `source` at offsets `o_i = (spacing_m * i, 0, 0)` and of `target` at `R o_i`
/// (`R` the rotation of `t_gt`, identity without one): `T (p + o_i) = T p + R o_i`, so `t_gt`
/// registers the tiled source onto the tiled target exactly as it does the pair.
///
/// # Shapes
/// `source`: `[n_s, 3]`, `target`: `[n_t, 3]` -> `[k n_s, 3]`, `[k n_t, 3]` (copy by copy) for
/// `k` copies; cut to the counts of [`Tiling::Points`].
pub fn tile(
    source: &PointCloud,
    target: &PointCloud,
    t_gt: Option<&Transform>,
    tiling: Tiling,
    spacing_m: f64,
) -> (PointCloud, PointCloud) {
    let per_copy = (source.len() + target.len()).max(1);
    let k = match tiling {
        Tiling::Copies(k) => k,
        Tiling::Points(total) => total.div_ceil(per_copy).max(1),
    };
    let r = t_gt
        .map(|t| t.fixed_view::<3, 3>(0, 0).into_owned())
        .unwrap_or_else(nalgebra::Matrix3::identity);
    let copies = |c: &PointCloud, rotate: bool| {
        let mut out = Vec::with_capacity(c.len() * k);
        for i in 0..k {
            let o = nalgebra::Vector3::new(spacing_m * i as f64, 0.0, 0.0);
            let o = if rotate { r * o } else { o };
            out.extend(c.points.iter().map(|p| {
                [
                    (p[0] as f64 + o.x) as f32,
                    (p[1] as f64 + o.y) as f32,
                    (p[2] as f64 + o.z) as f32,
                ]
            }));
        }
        PointCloud::new(out)
    };
    let (mut s, mut t) = (copies(source, false), copies(target, true));
    if let Tiling::Points(total) = tiling {
        let n_s = ((total as f64) * source.len() as f64 / per_copy as f64).round() as usize;
        s.points.truncate(n_s.max(1));
        t.points.truncate(total.saturating_sub(n_s).max(1));
    }
    (s, t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use d3former_common::cloud::transform_point;
    use nalgebra::{Rotation3, Vector3};

    #[test]
    fn the_ground_truth_registers_every_copy() {
        let src = PointCloud::new(vec![[0.1, 0.2, 0.3], [1.0, -0.5, 0.25]]);
        let mut t = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.7).to_homogeneous();
        t[(0, 3)] = 0.5;
        t[(2, 3)] = -1.0;
        let tgt = src.transformed(&t);
        let (ts, tt) = tile(&src, &tgt, Some(&t), Tiling::Copies(4), 10.0);
        assert_eq!((ts.len(), tt.len()), (8, 8));
        for (p, q) in ts.points.iter().zip(&tt.points) {
            let m = transform_point(&t, p);
            assert!((0..3).all(|i| (m[i] - q[i]).abs() < 1e-4), "{m:?} vs {q:?}");
        }
        // Copies are `spacing` apart along x in the source.
        assert!((ts.points[2][0] - ts.points[0][0] - 10.0).abs() < 1e-5);
        let (a, b) = tile(&src, &tgt, Some(&t), Tiling::Points(10), 10.0);
        assert_eq!((a.len(), b.len()), (5, 5));
    }
}
