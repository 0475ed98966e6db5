//! Virtual sensors: a Kinect-like depth camera and a spinning multi-beam LiDAR.

pub mod depth_camera;
pub mod lidar;
pub mod pose;

pub use depth_camera::{DepthCamera, DepthCameraConfig};
pub use lidar::{Lidar, LidarConfig, LidarPoint};
pub use pose::{camera_pose, lidar_pose, Pose};

/// `smoothstep(e0, e1, x)`: 0 below `e0`, 1 above `e1`, cubic in between.
pub(crate) fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}
