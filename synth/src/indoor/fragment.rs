//! Fragments: depth frames along a short stretch of the camera path, fused in
//! the first frame's camera coordinates and voxelised (barycentres).

use super::scene::IndoorScene;
use super::trajectory::Trajectory;
use crate::error::Result;
use crate::seed::{derive, NoiseRng, Stream};
use crate::sensor::{DepthCamera, DepthCameraConfig, Pose};
use d3former_common::geometry::voxel_downsample;
use d3former_common::PointCloud;
use nalgebra::Point3;
use serde::{Deserialize, Serialize};

/// How one fragment is made.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FragmentConfig {
    /// Depth frames fused per fragment (25).
    pub frames: u32,
    /// Camera path covered by one fragment (1.0 m).
    pub length_m: f32,
    /// Voxel size of the fused cloud (0.025 m, as 3DMatch).
    pub voxel_m: f32,
    pub camera: DepthCameraConfig,
}

impl Default for FragmentConfig {
    fn default() -> Self {
        Self { frames: 25, length_m: 1.0, voxel_m: 0.025, camera: DepthCameraConfig::default() }
    }
}

/// A fused fragment.
#[derive(Clone, Debug)]
pub struct Fragment {
    /// Points in the fragment frame: the camera frame of its first depth frame
    /// (x right, y down, z forward, as 3DMatch).
    pub cloud: PointCloud,
    /// Fragment frame -> world.
    pub pose: Pose,
}

/// Renders fragment `fragment` of scene `scene_index`: frames at arc lengths
/// `fragment * length_m + k * length_m / frames`.
///
/// # Shapes
/// `cloud.points`: `[m, 3]`, one barycentre per occupied 2.5 cm voxel.
pub fn render_fragment(
    scene: &IndoorScene,
    traj: &Trajectory,
    seed: u64,
    scene_index: u64,
    fragment: u64,
    cfg: &FragmentConfig,
) -> Result<Fragment> {
    let cam = DepthCamera::new(cfg.camera.clone());
    let frames = cfg.frames.max(1);
    let s0 = fragment as f32 * cfg.length_m;
    let pose0 = traj.pose_at(s0);
    let frag_from_world = pose0.inverse();
    let mut raw: Vec<[f32; 3]> = Vec::new(); // [n, 3]
    for k in 0..frames {
        let pose = traj.pose_at(s0 + k as f32 * cfg.length_m / frames as f32);
        let frag_from_cam = frag_from_world * pose;
        let mut rng = NoiseRng::new(derive(seed, Stream::IndoorNoise, &[scene_index, fragment, k as u64]));
        cam.capture(&scene.bvh, &pose, &mut rng, |p| {
            let q = frag_from_cam * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            raw.push([q.x as f32, q.y as f32, q.z as f32]);
        });
    }
    let grid = voxel_downsample(&raw, cfg.voxel_m)?;
    Ok(Fragment { cloud: PointCloud::new(grid.points), pose: pose0 })
}
