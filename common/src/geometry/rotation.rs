//! Rotations for the rotation-robustness protocol: seeded uniform rotations of SO(3),
//! turning a cloud about its centroid, and the fixed sweep that `bench rotation` runs.

use nalgebra::{Matrix4, Quaternion, Rotation3, Unit, UnitQuaternion, Vector3};
use rand::Rng;

use crate::Transform;

/// A uniformly distributed rotation (a normalised 4-D Gaussian quaternion).
///
/// The draws are four Box-Muller normals from `rng`, so a seeded generator gives the same
/// rotation on every platform.
pub fn uniform_rotation<R: Rng + ?Sized>(rng: &mut R) -> UnitQuaternion<f64> {
    let mut g = || {
        let u1: f64 = rng.random::<f64>().max(1e-300);
        let u2: f64 = rng.random();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    };
    let (w, i, j, k) = (g(), g(), g(), g());
    UnitQuaternion::from_quaternion(Quaternion::new(w, i, j, k))
}

/// A LiDAR-like turn: about z by a uniform angle in `[-yaw_cap_deg, yaw_cap_deg]`, then a
/// tilt by a uniform angle in `[0, tilt_max_deg]` about a uniform horizontal axis (full yaw
/// and a few degrees of pitch / roll, where a sweep's z is the sensor's vertical).
pub fn yaw_tilt_rotation<R: Rng + ?Sized>(
    rng: &mut R,
    yaw_cap_deg: f64,
    tilt_max_deg: f64,
) -> UnitQuaternion<f64> {
    let yaw = rng.random_range(-1.0..=1.0) * yaw_cap_deg.clamp(0.0, 180.0).to_radians();
    let azimuth = rng.random_range(0.0..std::f64::consts::TAU);
    let tilt = rng.random_range(0.0..=1.0) * tilt_max_deg.clamp(0.0, 180.0).to_radians();
    let horizontal = Unit::new_unchecked(Vector3::new(azimuth.cos(), azimuth.sin(), 0.0));
    UnitQuaternion::from_axis_angle(&horizontal, tilt)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
}

/// The centroid of `points` in `f64` (the origin for an empty cloud).
pub fn centroid(points: &[[f32; 3]]) -> Vector3<f64> {
    let mut c = Vector3::zeros();
    for p in points {
        c += Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    }
    if points.is_empty() {
        c
    } else {
        c / points.len() as f64
    }
}

/// `M = [R | c - R c]`: the rigid motion that turns a cloud by `rotation` about `center`.
pub fn turn_about(rotation: &UnitQuaternion<f64>, center: &Vector3<f64>) -> Transform {
    let r = rotation.to_rotation_matrix();
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(r.matrix());
    m.fixed_view_mut::<3, 1>(0, 3)
        .copy_from(&(center - r * center));
    m
}

/// Applies the rigid (or similarity) transform `m` to every point, in place, in `f64`.
pub fn transform_points(m: &Transform, points: &mut [[f32; 3]]) {
    for p in points.iter_mut() {
        let v = m * nalgebra::Vector4::new(p[0] as f64, p[1] as f64, p[2] as f64, 1.0);
        *p = [v[0] as f32, v[1] as f32, v[2] as f32];
    }
}

/// One rotation of [`so3_sweep`].
#[derive(Clone, Debug)]
pub struct SweepRotation {
    /// E.g. `"z 90"`, `"x 180"`, `"(1,1,1) 135"`.
    pub label: String,
    pub axis: [f64; 3],
    pub angle_deg: f64,
    pub rotation: UnitQuaternion<f64>,
}

/// The fixed rotation set of `bench rotation`: 6 axes x 4 angles (45, 90, 135, 180 deg)
/// = 24 rotations, plus the identity first.
///
/// The axes cover the sphere of directions (up to sign, which with angles up to 180 deg
/// covers SO(3) coarsely): the vertical `z` (yaw), the two horizontal axes `x`, `y`
/// (tilts), two horizontal diagonals and the space diagonal `(1, 1, 1)`.
pub fn so3_sweep() -> Vec<SweepRotation> {
    const AXES: [([f64; 3], &str); 6] = [
        ([0.0, 0.0, 1.0], "z"),
        ([1.0, 0.0, 0.0], "x"),
        ([0.0, 1.0, 0.0], "y"),
        ([1.0, 1.0, 1.0], "(1,1,1)"),
        ([1.0, -1.0, 0.0], "(1,-1,0)"),
        ([0.0, 1.0, -1.0], "(0,1,-1)"),
    ];
    let mut out = vec![SweepRotation {
        label: "identity".into(),
        axis: [0.0, 0.0, 1.0],
        angle_deg: 0.0,
        rotation: UnitQuaternion::identity(),
    }];
    for (axis, name) in AXES {
        let a = Unit::new_normalize(Vector3::from(axis));
        for angle_deg in [45.0f64, 90.0, 135.0, 180.0] {
            out.push(SweepRotation {
                label: format!("{name} {angle_deg:.0}"),
                axis: [a.x, a.y, a.z],
                angle_deg,
                rotation: UnitQuaternion::from_axis_angle(&a, angle_deg.to_radians()),
            });
        }
    }
    out
}

/// The source turns of the test-time rotation search (`register --rotations N`): `N`
/// rotations, the identity first.
///
/// Why this set: the learned models are trained on scans turned mostly about their
/// vertical `up` (the image's `y` for the indoor camera frames, `z` for LiDAR), so they
/// tolerate a large turn about it but little tilt. Each rotation takes one direction `d` of
/// a spherical Fibonacci lattice (both poles included, `up` first) to `up` and then turns by
/// 0 or 180 deg about `up`: whatever the source's true rotation `R`, some copy leaves a
/// residual `R R_k^-1` that tilts `up` by at most the lattice's covering radius (46.6 deg
/// for N = 24, 32.1 for N = 48) and turns about it by at most 90 deg plus that radius. `N`
/// odd: the last direction gets the 0-deg copy only.
pub fn search_rotations(n: usize, up: &Unit<Vector3<f64>>) -> Vec<UnitQuaternion<f64>> {
    // The lattice is built about z, then carried onto `up` (B R B^-1 with B: z -> up).
    let b = UnitQuaternion::rotation_between(&Vector3::z(), up).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    let dirs = n.div_ceil(2).max(1);
    let z = Vector3::z();
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let mut out = Vec::with_capacity(n);
    for i in 0..dirs {
        let cz = if dirs == 1 {
            1.0
        } else {
            1.0 - 2.0 * i as f64 / (dirs - 1) as f64
        };
        let r = (1.0 - cz * cz).max(0.0).sqrt();
        let phi = golden * i as f64;
        let d = Vector3::new(r * phi.cos(), r * phi.sin(), cz);
        // d -> z; the south pole (no unique shortest turn) by a half turn about x.
        let align = UnitQuaternion::rotation_between(&d, &z).unwrap_or_else(|| {
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
        });
        for yaw in [0.0, std::f64::consts::PI] {
            if out.len() < n {
                let about_z = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * align;
                out.push(b * about_z * b.inverse());
            }
        }
    }
    out
}

/// Angle (degrees) and unit axis of the rotation part of a rigid transform.
pub fn rotation_angle_axis(t: &Transform) -> (f64, [f64; 3]) {
    let r = Rotation3::from_matrix_unchecked(t.fixed_view::<3, 3>(0, 0).into_owned());
    match r.axis_angle() {
        Some((axis, angle)) => (angle.to_degrees(), [axis.x, axis.y, axis.z]),
        None => (0.0, [0.0, 0.0, 1.0]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn turning_keeps_the_centroid_and_distances() {
        let pts = vec![[1.0f32, 2.0, 3.0], [2.0, 2.0, 3.5], [0.5, 4.0, 2.0]];
        let c = centroid(&pts);
        let q = uniform_rotation(&mut ChaCha8Rng::seed_from_u64(3));
        let m = turn_about(&q, &c);
        let mut turned = pts.clone();
        transform_points(&m, &mut turned);
        assert!((centroid(&turned) - c).norm() < 1e-5);
        let d = |a: &[f32; 3], b: &[f32; 3]| {
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        };
        assert!((d(&pts[0], &pts[1]) - d(&turned[0], &turned[1])).abs() < 1e-5);
    }

    #[test]
    fn the_search_set_starts_at_the_identity_and_leaves_a_small_tilt_for_any_rotation() {
        let (y, z) = (Vector3::y_axis(), Vector3::z_axis());
        for n in [1, 2, 7, 24, 48] {
            let set = search_rotations(n, &y);
            assert_eq!(set.len(), n);
            assert!(set[0].angle() < 1e-12, "n {n}: first is not the identity");
            assert_eq!(set, search_rotations(n, &y), "deterministic");
        }
        // Covering: for seeded uniform rotations R, the best copy's residual R R_k^-1 tilts
        // `up` by at most the lattice's covering radius and turns about it by <= 90 deg +
        // that.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for (up, n, cover_deg) in [(z, 24, 47.0), (z, 48, 33.0), (y, 48, 33.0)] {
            let set = search_rotations(n, &up);
            let mut worst: f64 = 0.0;
            for _ in 0..2000 {
                let r = uniform_rotation(&mut rng);
                let best = set
                    .iter()
                    .map(|k| {
                        let e = r * k.inverse();
                        let tilt = (e * up.into_inner()).dot(&up).clamp(-1.0, 1.0);
                        (tilt.acos().to_degrees(), e.angle().to_degrees())
                    })
                    .filter(|&(tilt, _)| tilt <= cover_deg)
                    .map(|(_, angle)| angle)
                    .fold(f64::INFINITY, f64::min);
                worst = worst.max(best);
            }
            assert!(
                worst <= 90.0 + cover_deg + 1.0,
                "n {n}: some rotation leaves {worst} deg"
            );
        }
    }

    #[test]
    fn uniform_rotations_are_seeded_and_spread() {
        let a = uniform_rotation(&mut ChaCha8Rng::seed_from_u64(9));
        let b = uniform_rotation(&mut ChaCha8Rng::seed_from_u64(9));
        assert_eq!(a, b);
        // Haar measure: the mean angle of a uniform rotation is pi/2 + 2/pi = 126.5 deg.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let n = 4000;
        let mean = (0..n)
            .map(|_| uniform_rotation(&mut rng).angle().to_degrees())
            .sum::<f64>()
            / n as f64;
        assert!((mean - 126.5).abs() < 2.0, "mean angle {mean}");
    }

    #[test]
    fn yaw_tilt_turns_keep_the_vertical_within_the_tilt_and_cover_every_yaw() {
        let (mut max_tilt, mut yaws) = (0.0f64, Vec::new());
        for k in 0..400u64 {
            let q = yaw_tilt_rotation(&mut ChaCha8Rng::seed_from_u64(k), 180.0, 5.0);
            let r = q.to_rotation_matrix().into_inner();
            assert!(((r.transpose() * r) - nalgebra::Matrix3::identity()).norm() < 1e-12);
            assert!((r.determinant() - 1.0).abs() < 1e-12);
            // The image of z leaves the vertical by the tilt only.
            let z = r * Vector3::z();
            max_tilt = max_tilt.max(z.z.clamp(-1.0, 1.0).acos().to_degrees());
            // The image of x, seen from above: the yaw (up to the tilt's few degrees).
            let x = r * Vector3::x();
            yaws.push(x.y.atan2(x.x).to_degrees());
            // A rotation about the origin: no translation in its transform.
            assert!(q.to_homogeneous().fixed_view::<3, 1>(0, 3).norm() == 0.0);
        }
        assert!(
            max_tilt <= 5.0 + 1e-9 && max_tilt > 4.0,
            "max tilt {max_tilt}"
        );
        // Every 45-degree sector of yaw is hit.
        for sector in 0..8 {
            let lo = -180.0 + 45.0 * sector as f64;
            assert!(
                yaws.iter().any(|&y| y >= lo && y < lo + 45.0),
                "no yaw in [{lo}, {})",
                lo + 45.0
            );
        }
        // The cap bounds the yaw; without a tilt the vertical stays.
        for k in 0..50u64 {
            let r = yaw_tilt_rotation(&mut ChaCha8Rng::seed_from_u64(k), 30.0, 0.0)
                .to_rotation_matrix()
                .into_inner();
            let x = r * Vector3::x();
            assert!(x.y.atan2(x.x).to_degrees().abs() <= 30.0 + 1e-9);
            assert!((r * Vector3::z() - Vector3::z()).norm() < 1e-12);
        }
    }

    #[test]
    fn the_sweep_has_24_turns_and_horizontal_axes() {
        let s = so3_sweep();
        assert_eq!(s.len(), 25);
        assert!(
            s.iter()
                .filter(|r| r.axis[2].abs() < 1e-12 && r.angle_deg >= 90.0)
                .count()
                >= 8
        );
        for r in &s[1..] {
            assert!(
                (r.rotation.angle().to_degrees() - r.angle_deg).abs() < 1e-9,
                "{}",
                r.label
            );
        }
    }
}
