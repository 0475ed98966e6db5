//! Analytic ray casting: primitives (oriented boxes, capped cylinders, ellipsoids)
//! and a bounding-volume hierarchy over them.

pub mod bvh;
pub mod primitive;

pub use bvh::Bvh;
pub use primitive::{Material, Primitive};

use nalgebra::Vector3;

/// A ray `origin + t * dir`, `dir` of unit length, `t` in metres.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    pub origin: Vector3<f32>,
    pub dir: Vector3<f32>,
}

#[cfg(test)]
impl Ray {
    pub fn new(origin: Vector3<f32>, dir: Vector3<f32>) -> Self {
        Self {
            origin,
            dir: dir.normalize(),
        }
    }
}

/// Axis-aligned bounding box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    pub min: [f32; 3],
    pub max: [f32; 3],
}

impl Aabb {
    pub const EMPTY: Aabb = Aabb {
        min: [f32::INFINITY; 3],
        max: [f32::NEG_INFINITY; 3],
    };

    pub fn grow_point(&mut self, p: &Vector3<f32>) {
        for a in 0..3 {
            self.min[a] = self.min[a].min(p[a]);
            self.max[a] = self.max[a].max(p[a]);
        }
    }

    pub fn union(&self, o: &Aabb) -> Aabb {
        let mut r = *self;
        for a in 0..3 {
            r.min[a] = r.min[a].min(o.min[a]);
            r.max[a] = r.max[a].max(o.max[a]);
        }
        r
    }

    pub fn centre(&self, axis: usize) -> f32 {
        0.5 * (self.min[axis] + self.max[axis])
    }

    /// Slab test: entry distance if the ray meets the box within `[0, t_max]`.
    #[inline]
    pub fn hit(&self, origin: &[f32; 3], inv_dir: &[f32; 3], t_max: f32) -> Option<f32> {
        let mut t0 = 0.0f32;
        let mut t1 = t_max;
        for a in 0..3 {
            let ta = (self.min[a] - origin[a]) * inv_dir[a];
            let tb = (self.max[a] - origin[a]) * inv_dir[a];
            let (lo, hi) = if ta <= tb { (ta, tb) } else { (tb, ta) };
            // NaN (0 * inf) leaves the bound untouched: max/min ignore NaN.
            t0 = t0.max(lo);
            t1 = t1.min(hi);
            if t0 > t1 {
                return None;
            }
        }
        Some(t0)
    }
}
