//! What the metric tests share: poses built from an axis, an angle and a translation.

use crate::Transform;
use nalgebra::{Rotation3, Unit, Vector3};

/// The rigid motion that turns by `angle_deg` about `axis`, then translates by `t`.
pub fn pose(axis: Vector3<f64>, angle_deg: f64, t: Vector3<f64>) -> Transform {
    let r = Rotation3::from_axis_angle(&Unit::new_normalize(axis), angle_deg.to_radians());
    let mut m = r.to_homogeneous();
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
    m
}
