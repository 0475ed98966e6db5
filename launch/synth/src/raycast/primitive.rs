//! Ray-primitive intersection in the primitive's local frame.
//!
//! Every primitive is a shape centred at the local origin, placed by a rotation
//! (local -> world) and a translation. Only entry hits count: a ray starting
//! inside a primitive passes through it (the sensor never sees a back face).

use super::{Aabb, Ray};
use nalgebra::{Matrix3, Rotation3, Vector3};

/// Smallest accepted hit distance (m): hits closer than this are self-hits.
pub const T_EPS: f32 = 1e-4;

/// The local shape.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// Box with half extents along local x, y, z.
    Cuboid { half: Vector3<f32> },
    /// Capped cylinder along local z.
    Cylinder { radius: f32, half_height: f32 },
    /// Ellipsoid with semi-axes along local x, y, z.
    Ellipsoid { radii: Vector3<f32> },
}

/// Surface properties the sensors read.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    /// Diffuse reflectivity in [0, 1]: LiDAR intensity and return probability.
    pub reflectivity: f32,
    /// Probability in [0, 1] that a ray passes through (foliage, glass, fences).
    pub porosity: f32,
}

impl Material {
    pub const MATTE: Material = Material {
        reflectivity: 0.6,
        porosity: 0.0,
    };

    pub fn new(reflectivity: f32, porosity: f32) -> Self {
        Self {
            reflectivity,
            porosity,
        }
    }
}

/// A placed shape.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Primitive {
    pub shape: Shape,
    /// Local -> world rotation.
    pub rot: Matrix3<f32>,
    /// Centre in world coordinates.
    pub pos: Vector3<f32>,
    pub material: Material,
}

impl Primitive {
    /// A box rotated by `yaw` (rad) about world z.
    pub fn cuboid(centre: [f32; 3], half: [f32; 3], yaw: f32) -> Self {
        Self::cuboid_rot(centre, half, yaw_rotation(yaw))
    }

    pub fn cuboid_rot(centre: [f32; 3], half: [f32; 3], rot: Matrix3<f32>) -> Self {
        Self {
            shape: Shape::Cuboid {
                half: Vector3::from(half),
            },
            rot,
            pos: Vector3::from(centre),
            material: Material::MATTE,
        }
    }

    /// A box spanning the axis-aligned corners `lo`..`hi`.
    pub fn aabox(lo: [f32; 3], hi: [f32; 3]) -> Self {
        let c = [
            0.5 * (lo[0] + hi[0]),
            0.5 * (lo[1] + hi[1]),
            0.5 * (lo[2] + hi[2]),
        ];
        let h = [
            0.5 * (hi[0] - lo[0]),
            0.5 * (hi[1] - lo[1]),
            0.5 * (hi[2] - lo[2]),
        ];
        Self::cuboid(c, h, 0.0)
    }

    /// A vertical cylinder (axis = world z).
    pub fn cylinder(centre: [f32; 3], radius: f32, half_height: f32) -> Self {
        Self::cylinder_rot(centre, radius, half_height, Matrix3::identity())
    }

    /// A cylinder whose local z axis is mapped by `rot`.
    pub fn cylinder_rot(
        centre: [f32; 3],
        radius: f32,
        half_height: f32,
        rot: Matrix3<f32>,
    ) -> Self {
        Self {
            shape: Shape::Cylinder {
                radius,
                half_height,
            },
            rot,
            pos: Vector3::from(centre),
            material: Material::MATTE,
        }
    }

    pub fn ellipsoid(centre: [f32; 3], radii: [f32; 3], yaw: f32) -> Self {
        Self {
            shape: Shape::Ellipsoid {
                radii: Vector3::from(radii),
            },
            rot: yaw_rotation(yaw),
            pos: Vector3::from(centre),
            material: Material::MATTE,
        }
    }

    pub fn sphere(centre: [f32; 3], radius: f32) -> Self {
        Self::ellipsoid(centre, [radius; 3], 0.0)
    }

    pub fn with_material(mut self, material: Material) -> Self {
        self.material = material;
        self
    }

    /// Half extents of the local bounding box.
    fn local_half(&self) -> Vector3<f32> {
        match self.shape {
            Shape::Cuboid { half } => half,
            Shape::Cylinder {
                radius,
                half_height,
            } => Vector3::new(radius, radius, half_height),
            Shape::Ellipsoid { radii } => radii,
        }
    }

    /// World-space bounding box.
    pub fn aabb(&self) -> Aabb {
        let h = self.local_half();
        let mut b = Aabb::EMPTY;
        for corner in 0..8 {
            let s = Vector3::new(
                if corner & 1 == 0 { -h.x } else { h.x },
                if corner & 2 == 0 { -h.y } else { h.y },
                if corner & 4 == 0 { -h.z } else { h.z },
            );
            b.grow_point(&(self.pos + self.rot * s));
        }
        b
    }

    /// Entry distance and world unit normal (facing the ray) of the first hit
    /// with `T_EPS < t < t_max`.
    pub fn intersect(&self, ray: &Ray, t_max: f32) -> Option<(f32, Vector3<f32>)> {
        let o = self.rot.tr_mul(&(ray.origin - self.pos));
        let d = self.rot.tr_mul(&ray.dir);
        let (t, n_local) = match self.shape {
            Shape::Cuboid { half } => hit_cuboid(&o, &d, &half)?,
            Shape::Cylinder {
                radius,
                half_height,
            } => hit_cylinder(&o, &d, radius, half_height)?,
            Shape::Ellipsoid { radii } => hit_ellipsoid(&o, &d, &radii)?,
        };
        if t <= T_EPS || t >= t_max {
            return None;
        }
        Some((t, (self.rot * n_local).normalize()))
    }
}

/// Rotation about world z by `yaw` radians.
pub fn yaw_rotation(yaw: f32) -> Matrix3<f32> {
    *Rotation3::from_axis_angle(&Vector3::z_axis(), yaw).matrix()
}

fn hit_cuboid(o: &Vector3<f32>, d: &Vector3<f32>, h: &Vector3<f32>) -> Option<(f32, Vector3<f32>)> {
    let mut t_in = f32::NEG_INFINITY;
    let mut t_out = f32::INFINITY;
    let mut axis_in = 0;
    for a in 0..3 {
        if d[a].abs() < 1e-12 {
            if o[a].abs() > h[a] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / d[a];
        let (t0, t1) = {
            let ta = (-h[a] - o[a]) * inv;
            let tb = (h[a] - o[a]) * inv;
            if ta < tb {
                (ta, tb)
            } else {
                (tb, ta)
            }
        };
        if t0 > t_in {
            t_in = t0;
            axis_in = a;
        }
        t_out = t_out.min(t1);
    }
    if t_in > t_out || t_in <= T_EPS {
        return None;
    }
    let mut n = Vector3::zeros();
    n[axis_in] = -d[axis_in].signum();
    Some((t_in, n))
}

fn hit_cylinder(
    o: &Vector3<f32>,
    d: &Vector3<f32>,
    r: f32,
    hh: f32,
) -> Option<(f32, Vector3<f32>)> {
    let mut best: Option<(f32, Vector3<f32>)> = None;
    let a = d.x * d.x + d.y * d.y;
    if a > 1e-12 {
        let b = 2.0 * (o.x * d.x + o.y * d.y);
        let c = o.x * o.x + o.y * o.y - r * r;
        let disc = b * b - 4.0 * a * c;
        if disc >= 0.0 {
            let t = (-b - disc.sqrt()) / (2.0 * a);
            let z = o.z + t * d.z;
            if t > T_EPS && z.abs() <= hh {
                best = Some((t, Vector3::new(o.x + t * d.x, o.y + t * d.y, 0.0)));
            }
        }
    }
    if d.z.abs() > 1e-12 {
        let zc = if d.z > 0.0 { -hh } else { hh };
        let t = (zc - o.z) / d.z;
        let (x, y) = (o.x + t * d.x, o.y + t * d.y);
        if t > T_EPS && x * x + y * y <= r * r && best.is_none_or(|(tb, _)| t < tb) {
            best = Some((t, Vector3::new(0.0, 0.0, -d.z.signum())));
        }
    }
    best
}

fn hit_ellipsoid(
    o: &Vector3<f32>,
    d: &Vector3<f32>,
    radii: &Vector3<f32>,
) -> Option<(f32, Vector3<f32>)> {
    let os = o.component_div(radii);
    let ds = d.component_div(radii);
    let a = ds.dot(&ds);
    let b = 2.0 * os.dot(&ds);
    let c = os.dot(&os) - 1.0;
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 || c < 0.0 {
        return None; // miss, or the origin is inside
    }
    let t = (-b - disc.sqrt()) / (2.0 * a);
    if t <= T_EPS {
        return None;
    }
    let p = o + d * t;
    Some((t, p.component_div(radii).component_div(radii)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ray(o: [f32; 3], d: [f32; 3]) -> Ray {
        Ray::new(Vector3::from(o), Vector3::from(d))
    }

    #[test]
    fn box_hit_distance_and_normal() {
        let b = Primitive::aabox([1.0, -1.0, -1.0], [2.0, 1.0, 1.0]);
        let (t, n) = b
            .intersect(&ray([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]), 100.0)
            .unwrap();
        assert!((t - 1.0).abs() < 1e-6);
        assert!((n - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-6);
        // Oblique: from (0,0,0) towards (1, 0.5, 0): hits x=1 at t = sqrt(1.25).
        let (t, _) = b
            .intersect(&ray([0.0, 0.0, 0.0], [1.0, 0.5, 0.0]), 100.0)
            .unwrap();
        assert!((t - 1.25f32.sqrt()).abs() < 1e-5);
        assert!(b
            .intersect(&ray([0.0, 0.0, 0.0], [-1.0, 0.0, 0.0]), 100.0)
            .is_none());
        assert!(b
            .intersect(&ray([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]), 0.5)
            .is_none());
        // From inside: no hit.
        assert!(b
            .intersect(&ray([1.5, 0.0, 0.0], [1.0, 0.0, 0.0]), 100.0)
            .is_none());
    }

    #[test]
    fn rotated_box_hits_its_rotated_face() {
        // A 45-degree yawed cube of half size 1 at x = 3: the nearest point
        // along +x is the corner at 3 - sqrt(2).
        let b = Primitive::cuboid(
            [3.0, 0.0, 0.0],
            [1.0, 1.0, 1.0],
            std::f32::consts::FRAC_PI_4,
        );
        let (t, _) = b
            .intersect(&ray([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]), 100.0)
            .unwrap();
        assert!((t - (3.0 - 2f32.sqrt())).abs() < 1e-5);
    }

    #[test]
    fn plane_like_slab_hit_at_grazing_angle() {
        // A floor slab z in [-0.1, 0]: ray from height 1.5 going down at 30 deg
        // below horizontal hits at t = 1.5 / sin(30 deg) = 3.
        let floor = Primitive::aabox([-50.0, -50.0, -0.1], [50.0, 50.0, 0.0]);
        let a = 30f32.to_radians();
        let (t, n) = floor
            .intersect(&ray([0.0, 0.0, 1.5], [a.cos(), 0.0, -a.sin()]), 100.0)
            .unwrap();
        assert!((t - 3.0).abs() < 1e-4);
        assert!((n.z - 1.0).abs() < 1e-6);
    }

    #[test]
    fn cylinder_side_and_cap() {
        let c = Primitive::cylinder([5.0, 0.0, 0.0], 0.5, 1.0);
        let (t, n) = c
            .intersect(&ray([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]), 100.0)
            .unwrap();
        assert!((t - 4.5).abs() < 1e-5);
        assert!((n.x + 1.0).abs() < 1e-6);
        // From above, straight down onto the top cap at z = 1.
        let (t, n) = c
            .intersect(&ray([5.2, 0.0, 3.0], [0.0, 0.0, -1.0]), 100.0)
            .unwrap();
        assert!((t - 2.0).abs() < 1e-5);
        assert!((n.z - 1.0).abs() < 1e-6);
        // Passing above the cap: miss.
        assert!(c
            .intersect(&ray([0.0, 0.0, 1.5], [1.0, 0.0, 0.0]), 100.0)
            .is_none());
        // A horizontal cylinder (local z -> world x) hit from above.
        let rot =
            *Rotation3::from_axis_angle(&Vector3::y_axis(), std::f32::consts::FRAC_PI_2).matrix();
        let h = Primitive::cylinder_rot([0.0, 0.0, 0.0], 0.2, 2.0, rot);
        let (t, _) = h
            .intersect(&ray([1.0, 0.0, 1.0], [0.0, 0.0, -1.0]), 100.0)
            .unwrap();
        assert!((t - 0.8).abs() < 1e-5);
    }

    #[test]
    fn sphere_and_ellipsoid() {
        let s = Primitive::sphere([0.0, 0.0, 10.0], 2.0);
        let (t, n) = s
            .intersect(&ray([0.0, 0.0, 0.0], [0.0, 0.0, 1.0]), 100.0)
            .unwrap();
        assert!((t - 8.0).abs() < 1e-5);
        assert!((n.z + 1.0).abs() < 1e-6);
        let e = Primitive::ellipsoid([0.0, 10.0, 0.0], [1.0, 3.0, 1.0], 0.0);
        let (t, _) = e
            .intersect(&ray([0.0, 0.0, 0.0], [0.0, 1.0, 0.0]), 100.0)
            .unwrap();
        assert!((t - 7.0).abs() < 1e-5);
    }

    #[test]
    fn aabb_of_rotated_box_contains_corners() {
        let b = Primitive::cuboid(
            [0.0, 0.0, 0.0],
            [1.0, 1.0, 1.0],
            std::f32::consts::FRAC_PI_4,
        );
        let bb = b.aabb();
        assert!((bb.max[0] - 2f32.sqrt()).abs() < 1e-5);
        assert!((bb.max[2] - 1.0).abs() < 1e-6);
    }
}
