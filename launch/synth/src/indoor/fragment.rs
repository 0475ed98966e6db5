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
use std::collections::HashMap;

/// How one fragment is made.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FragmentConfig {
    /// Depth frames fused per fragment (25).
    pub frames: u32,
    /// Camera path covered by one fragment (0.6 m: with the 3.5 m range and 20 deg yaw sweep it gives
    /// fragments of about 17k points at 2.5 cm, like the real 3DMatch ones).
    pub length_m: f32,
    /// Voxel size of the fused cloud (0.025 m, as 3DMatch).
    pub voxel_m: f32,
    /// Fusion thinning (a stand-in for TSDF averaging): a voxel is dropped when
    /// it holds fewer than this fraction of the raw points of its fullest
    /// 26-neighbour (0.25), which removes the noise tails that would make
    /// surfaces two or three voxels thick. 0 keeps every voxel.
    pub thin_ratio: f32,
    pub camera: DepthCameraConfig,
}

impl Default for FragmentConfig {
    fn default() -> Self {
        Self {
            frames: 25,
            length_m: 0.6,
            voxel_m: 0.025,
            thin_ratio: 0.25,
            camera: DepthCameraConfig {
                pixel_stride: 2,
                ..Default::default()
            },
        }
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
        let mut rng = NoiseRng::new(derive(
            seed,
            Stream::IndoorNoise,
            &[scene_index, fragment, k as u64],
        ));
        cam.capture(&scene.bvh, &pose, &mut rng, |p| {
            let q = frag_from_cam * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            raw.push([q.x as f32, q.y as f32, q.z as f32]);
        });
    }
    let grid = voxel_downsample(&raw, cfg.voxel_m)?;
    let points = thin_by_support(&grid.points, &grid.counts, cfg.voxel_m, cfg.thin_ratio);
    Ok(Fragment {
        cloud: PointCloud::new(points),
        pose: pose0,
    })
}

/// Keeps the voxels (barycentres `points` with raw counts `counts`) holding at
/// least `ratio` times the count of their fullest 26-neighbour; order is kept.
///
/// # Shapes
/// `points`: `[m, 3]`, `counts`: `[m]`; result `[k, 3]`, k <= m.
pub fn thin_by_support(
    points: &[[f32; 3]],
    counts: &[u32],
    voxel_m: f32,
    ratio: f32,
) -> Vec<[f32; 3]> {
    if ratio <= 0.0 {
        return points.to_vec();
    }
    let key = |p: &[f32; 3]| p.map(|c| (c / voxel_m).floor() as i32);
    let map: HashMap<[i32; 3], u32> = points
        .iter()
        .zip(counts)
        .map(|(p, &c)| (key(p), c))
        .collect();
    points
        .iter()
        .zip(counts)
        .filter(|(p, &c)| {
            let k = key(p);
            let mut best = 0u32;
            for dz in -1..=1 {
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        if let Some(&n) = map.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) {
                            best = best.max(n);
                        }
                    }
                }
            }
            c as f32 >= ratio * best as f32
        })
        .map(|(p, _)| *p)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thinning_drops_sparse_noise_voxels_beside_dense_ones() {
        let v = 0.025;
        let pts = [[0.01, 0.01, 0.01], [0.035, 0.01, 0.01], [0.2, 0.2, 0.2]];
        // A dense voxel, a sparse neighbour (1 of 40), an isolated sparse voxel.
        let kept = thin_by_support(&pts, &[40, 1, 1], v, 0.25);
        assert_eq!(kept, vec![pts[0], pts[2]]);
        assert_eq!(thin_by_support(&pts, &[40, 1, 1], v, 0.0).len(), 3);
        assert_eq!(thin_by_support(&pts, &[40, 10, 1], v, 0.25).len(), 3);
    }
}
