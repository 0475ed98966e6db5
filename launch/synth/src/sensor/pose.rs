//! Sensor poses in a z-up world.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// A rigid sensor pose: maps sensor coordinates into world coordinates.
pub type Pose = Isometry3<f64>;

/// Camera pose from position and yaw / pitch / roll (radians) in a z-up world.
///
/// Camera axes follow the RGB-D (OpenCV) convention: x right, y down, z forward
/// (the frame 3DMatch fragments are expressed in). Yaw turns about world z from
/// +x, pitch raises the optical axis, roll turns about it.
pub fn camera_pose(position: [f64; 3], yaw: f64, pitch: f64, roll: f64) -> Pose {
    let f = Vector3::new(
        pitch.cos() * yaw.cos(),
        pitch.cos() * yaw.sin(),
        pitch.sin(),
    );
    let right0 = f.cross(&Vector3::z()).normalize();
    let down0 = f.cross(&right0);
    let (s, c) = roll.sin_cos();
    let right = right0 * c + down0 * s;
    let down = down0 * c - right0 * s;
    let m = Matrix3::from_columns(&[right, down, f]);
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
    Isometry3::from_parts(Translation3::from(Vector3::from(position)), rot)
}

/// LiDAR pose: x forward, y left, z up, heading `yaw`, tilted by `pitch`
/// (nose up positive) and `roll`.
pub fn lidar_pose(position: [f64; 3], yaw: f64, pitch: f64, roll: f64) -> Pose {
    let rot = UnitQuaternion::from_euler_angles(roll, -pitch, yaw);
    Isometry3::from_parts(Translation3::from(Vector3::from(position)), rot)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn camera_axes_follow_opencv_convention() {
        let p = camera_pose([1.0, 2.0, 1.5], 0.0, 0.0, 0.0);
        // Forward (camera z) is world +x, right (camera x) is world -y, down is -z.
        let fwd = p * Point3::new(0.0, 0.0, 1.0);
        assert!((fwd.coords - Vector3::new(2.0, 2.0, 1.5)).norm() < 1e-12);
        let right = p.rotation * Vector3::x();
        assert!((right - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
        let down = p.rotation * Vector3::y();
        assert!((down - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
        // Looking 30 degrees down: the optical axis has z = -sin(30).
        let q = camera_pose([0.0; 3], 1.0, -std::f64::consts::FRAC_PI_6, 0.1);
        let f = q.rotation * Vector3::z();
        assert!((f.z + 0.5).abs() < 1e-4);
    }

    #[test]
    fn lidar_yaw_turns_forward_axis() {
        let p = lidar_pose([0.0; 3], std::f64::consts::FRAC_PI_2, 0.0, 0.0);
        assert!((p.rotation * Vector3::x() - Vector3::y()).norm() < 1e-12);
        let q = lidar_pose([0.0; 3], 0.0, 0.1, 0.0);
        assert!((q.rotation * Vector3::x()).z > 0.09);
    }
}
