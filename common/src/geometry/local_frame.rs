//! Local reference frames: one rotation per query point, built from its neighbourhood
//! alone, so that neighbour offsets expressed in it do not depend on the cloud's frame.
//!
//! Why: a KPConv kernel is a fixed set of points in the cloud's coordinates, so its
//! response turns with the cloud and a model trained on upright scans sees a tilted one as
//! new geometry. Offsets expressed in a frame that turns with the surface make the
//! correlation, and everything built on it, independent of the rotation (up to sampling).
//!
//! The frame of query `q` with neighbours `p_j` (the rows of a radius-limited neighbour
//! table): the weighted covariance `C = sum_j w_j d_j d_j^T` of the offsets `d_j = p_j - q`
//! about the query itself, with `w_j = r - |d_j|` and `r` just beyond the farthest
//! neighbour, so a neighbour that enters or leaves the table at its edge changes the frame
//! continuously. `x` is the eigenvector of the largest eigenvalue, `z` that of the smallest
//! (the normal), each signed so that the weighted sum of the offsets projected on it is
//! non-negative (the sign rule of SHOT, Tombari et al. 2010); `y = z x x` makes it right
//! handed. A query with no neighbour besides itself gets the identity: its only offset is
//! zero, which every frame maps to zero.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rayon::prelude::*;

use super::pyramid::NeighborTable;

/// A frame as its three unit axes (rows): `frame * d` expresses the offset `d` in it.
pub type LocalFrame = [[f32; 3]; 3];

const IDENTITY: LocalFrame = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// The local frame of every query of `table` (queries `query`, neighbours in `support`).
///
/// Deterministic: each frame depends only on its own row, so the thread count does not
/// change a bit.
pub fn local_frames(
    query: &[[f32; 3]],
    support: &[[f32; 3]],
    table: &NeighborTable,
) -> Vec<LocalFrame> {
    (0..table.num_queries.min(query.len()))
        .into_par_iter()
        .with_min_len(64)
        .map(|q| {
            let centre = query[q];
            let offsets = table
                .row(q)
                .iter()
                .filter(|&&j| (j as usize) < support.len())
                .map(|&j| {
                    let p = support[j as usize];
                    Vector3::new(
                        (p[0] - centre[0]) as f64,
                        (p[1] - centre[1]) as f64,
                        (p[2] - centre[2]) as f64,
                    )
                });
            frame_of_offsets(offsets)
        })
        .collect()
}

/// The frame of one neighbourhood given as offsets from the query (see the module text).
pub fn frame_of_offsets(offsets: impl Iterator<Item = Vector3<f64>> + Clone) -> LocalFrame {
    let reach = offsets.clone().map(|d| d.norm()).fold(0.0f64, f64::max);
    if reach.is_nan() || reach <= 0.0 {
        return IDENTITY;
    }
    // 1% beyond the farthest neighbour: it keeps a small weight, so two neighbours alone
    // still define an axis.
    let r = reach * 1.01;
    let mut cov = Matrix3::zeros();
    for d in offsets.clone() {
        cov += (r - d.norm()) * d * d.transpose();
    }
    let eig = SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let signed = |axis: Vector3<f64>| {
        let s: f64 = offsets.clone().map(|d| (r - d.norm()) * d.dot(&axis)).sum();
        if s < 0.0 {
            -axis
        } else {
            axis
        }
    };
    let x = signed(eig.eigenvectors.column(order[2]).into_owned());
    let z = signed(eig.eigenvectors.column(order[0]).into_owned());
    let y = z.cross(&x);
    let (xn, yn, zn) = (x.norm(), y.norm(), z.norm());
    if !(xn > 0.5 && yn > 0.5 && zn > 0.5) {
        return IDENTITY;
    }
    let row = |v: Vector3<f64>, n: f64| [(v.x / n) as f32, (v.y / n) as f32, (v.z / n) as f32];
    [row(x, xn), row(y, yn), row(z, zn)]
}

/// `frame * d`: the offset `d` in the frame's coordinates.
#[inline]
pub fn to_frame(frame: &LocalFrame, d: [f32; 3]) -> [f32; 3] {
    let dot = |a: &[f32; 3]| a[0] * d[0] + a[1] * d[1] + a[2] * d[2];
    [dot(&frame[0]), dot(&frame[1]), dot(&frame[2])]
}

/// `d` in cylindrical coordinates about the frame's normal (its `z` axis): the distance
/// from the normal's line, zero, and the height along the normal, `[sqrt(|d|^2 - h^2), 0,
/// h]` with `h = z . d`.
///
/// Why: only the normal enters, and the in-plane axes are what noise decides on the
/// near-flat neighbourhoods of real scans (`benches/lrf_agreement.py`: on the real 3DMatch
/// pair the full frames of corresponding points agree within 30 deg for 8 % of them, the
/// normals as lines for 79 %). The price is the azimuth of the offsets, as a spin image
/// (Johnson and Hebert 1999) gives it up.
#[inline]
pub fn to_cylinder(frame: &LocalFrame, d: [f32; 3]) -> [f32; 3] {
    let z = &frame[2];
    let h = z[0] * d[0] + z[1] * d[1] + z[2] * d[2];
    let rho2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2] - h * h;
    [rho2.max(0.0).sqrt(), 0.0, h]
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    /// A bumpy, asymmetric patch: no two principal directions tie.
    fn patch() -> Vec<[f32; 3]> {
        let mut pts = vec![[0.0f32; 3]];
        for i in 0..9 {
            for j in 0..5 {
                let (u, v) = (i as f32 * 0.02 - 0.07, j as f32 * 0.02 - 0.05);
                pts.push([u, v, 0.6 * u * u + 0.2 * v * v + 0.05 * u * v + 0.01 * u]);
            }
        }
        pts
    }

    fn table_all(n: usize) -> NeighborTable {
        NeighborTable {
            indices: (0..n as u32).collect(),
            num_queries: 1,
            k: n,
            num_support: n,
        }
    }

    #[test]
    fn offsets_in_the_frame_do_not_depend_on_a_rotation_of_the_cloud() {
        let pts = patch();
        let table = table_all(pts.len());
        let f = local_frames(&pts[..1], &pts, &table)[0];
        let r = Rotation3::from_euler_angles(1.1, -0.4, 2.5);
        let turned: Vec<[f32; 3]> = pts
            .iter()
            .map(|p| {
                let v = r * Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                [v.x as f32, v.y as f32, v.z as f32]
            })
            .collect();
        let g = local_frames(&turned[..1], &turned, &table)[0];
        let mut worst = 0f32;
        for (p, t) in pts.iter().zip(&turned) {
            let (a, b) = (to_frame(&f, *p), to_frame(&g, *t));
            for k in 0..3 {
                worst = worst.max((a[k] - b[k]).abs());
            }
        }
        assert!(worst < 1e-5, "offsets in the frame moved by {worst}");
        // And the raw offsets do move, so the test can fail.
        let moved = pts
            .iter()
            .zip(&turned)
            .map(|(p, t)| (p[0] - t[0]).abs().max((p[2] - t[2]).abs()))
            .fold(0f32, f32::max);
        assert!(moved > 0.01);
    }

    #[test]
    fn the_frame_is_a_right_handed_rotation_with_the_normal_as_z() {
        let pts = patch();
        let f = local_frames(&pts[..1], &pts, &table_all(pts.len()))[0];
        let m = Matrix3::from_fn(|i, j| f[i][j] as f64);
        assert!((m * m.transpose() - Matrix3::identity()).amax() < 1e-5);
        assert!((m.determinant() - 1.0).abs() < 1e-5);
        // The patch bends up from its tangent plane z = 0: the normal is about +-z and
        // signed towards the side the neighbours lie on.
        assert!(f[2][2] > 0.95, "z axis {:?}", f[2]);
        // The longer side of the patch (u, along x) is the first axis.
        assert!(f[0][0].abs() > 0.95, "x axis {:?}", f[0]);
    }

    #[test]
    fn cylindrical_offsets_ignore_a_turn_about_the_normal_and_keep_the_length() {
        let pts = patch();
        let f = local_frames(&pts[..1], &pts, &table_all(pts.len()))[0];
        // The same frame turned about its normal by 50 deg: the in-plane axes that noise
        // decides on a flat neighbourhood.
        let (c, s) = (50f32.to_radians().cos(), 50f32.to_radians().sin());
        let mix = |a: [f32; 3], b: [f32; 3], u: f32, v: f32| {
            [
                u * a[0] + v * b[0],
                u * a[1] + v * b[1],
                u * a[2] + v * b[2],
            ]
        };
        let g = [mix(f[0], f[1], c, s), mix(f[0], f[1], -s, c), f[2]];
        let mut moved = 0f32;
        for p in &pts {
            let (a, b) = (to_cylinder(&f, *p), to_cylinder(&g, *p));
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() < 1e-5, "{a:?} vs {b:?}");
            }
            assert_eq!(a[1], 0.0);
            let len = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            assert!((len - (a[0] * a[0] + a[2] * a[2]).sqrt()).abs() < 1e-5);
            let (x, y) = (to_frame(&f, *p), to_frame(&g, *p));
            moved = moved.max((x[0] - y[0]).abs());
        }
        // The full frame's offsets do move, so the test can fail.
        assert!(moved > 0.01, "{moved}");
    }

    #[test]
    fn a_lonely_query_and_shadow_rows_give_the_identity() {
        let pts = vec![[1.0f32, 2.0, 3.0]];
        let table = NeighborTable {
            indices: vec![0, 1, 1],
            num_queries: 1,
            k: 3,
            num_support: 1,
        };
        assert_eq!(local_frames(&pts, &pts, &table)[0], IDENTITY);
    }
}
