//! The point cloud and transform types every stage shares.

use nalgebra::{Matrix4, Point3, Vector3};

/// A rigid transform as a homogeneous 4x4 matrix in `f64`.
///
/// Name variables after what they map: `t_target_source` maps source points into
/// the target frame.
pub type Transform = Matrix4<f64>;

/// An unordered set of 3D points, stored as contiguous `[x, y, z]` in `f32` metres.
///
/// The layout is `[n, 3]` row-major so it can be viewed as `&[f32]` (via
/// [`PointCloud::as_flat`]) without copying, e.g. to build a tensor.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    pub points: Vec<[f32; 3]>,
}

impl PointCloud {
    pub fn new(points: Vec<[f32; 3]>) -> Self {
        Self { points }
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The points as a flat `[n * 3]` slice.
    pub fn as_flat(&self) -> &[f32] {
        bytemuck::cast_slice(&self.points)
    }

    /// A copy with every point mapped by `t` (computed in `f64`).
    pub fn transformed(&self, t: &Transform) -> PointCloud {
        PointCloud::new(self.points.iter().map(|p| transform_point(t, p)).collect())
    }

    /// Axis-aligned bounds `(min, max)`; `None` for an empty cloud.
    pub fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        let first = *self.points.first()?;
        let mut lo = first;
        let mut hi = first;
        for p in &self.points {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        Some((lo, hi))
    }
}

/// Maps one point by a homogeneous transform, in `f64`.
pub fn transform_point(t: &Transform, p: &[f32; 3]) -> [f32; 3] {
    let q = t.transform_point(&Point3::new(p[0] as f64, p[1] as f64, p[2] as f64));
    [q.x as f32, q.y as f32, q.z as f32]
}

/// `[f32; 3]` to an `f64` vector.
pub fn to_vec3(p: &[f32; 3]) -> Vector3<f64> {
    Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transform_moves_points_and_bounds_follow() {
        let cloud = PointCloud::new(vec![[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]]);
        let mut t = Transform::identity();
        t[(0, 3)] = 1.0;
        let moved = cloud.transformed(&t);
        assert_eq!(moved.points[1], [2.0, 2.0, 3.0]);
        assert_eq!(moved.bounds(), Some(([1.0, 0.0, 0.0], [2.0, 2.0, 3.0])));
        assert_eq!(PointCloud::default().bounds(), None);
        assert_eq!(cloud.as_flat().len(), 6);
    }
}
