//! A Kinect-like depth camera: pinhole ray casting with depth-dependent axial
//! noise, disparity quantisation and dropouts.

use super::{smoothstep, Pose};
use crate::raycast::{Bvh, Ray};
use crate::seed::NoiseRng;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Depth camera model. Defaults: a 320 x 240 Kinect-like sensor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DepthCameraConfig {
    /// Image width in pixels (320).
    pub width: u32,
    /// Image height in pixels (240).
    pub height: u32,
    /// Horizontal field of view (58 deg).
    pub hfov_deg: f32,
    /// Vertical field of view (45 deg).
    pub vfov_deg: f32,
    /// Nearest valid depth (0.3 m).
    pub min_depth_m: f32,
    /// Farthest valid depth (3.5 m).
    pub max_depth_m: f32,
    /// Cast every `pixel_stride`-th pixel in each direction (1 = all).
    pub pixel_stride: u32,
    /// Axial noise sigma = a + b (z - z0)^2 (Nguyen et al. 2012): a = 0.0012 m.
    pub axial_noise_a_m: f32,
    /// b = 0.0019 per m.
    pub axial_noise_b_per_m: f32,
    /// z0 = 0.4 m.
    pub axial_noise_z0_m: f32,
    /// Disparity quantisation: depth steps of `c z^2` (Kinect: c = 2.85e-3 per m).
    pub quantisation_per_m: f32,
    /// Lateral (pixel) jitter sigma (0.3 px).
    pub lateral_noise_px: f32,
    /// Incidence angles from which returns start to drop (65 deg) ...
    pub grazing_start_deg: f32,
    /// ... to where all are dropped (85 deg).
    pub grazing_end_deg: f32,
    /// Depth from which returns start to drop (1.8 m) ...
    pub far_dropout_start_m: f32,
    /// ... reaching this drop probability at `max_depth_m` (0.97).
    pub far_dropout_max: f32,
    /// Drop probability everywhere (0.01).
    pub base_dropout: f32,
}

impl Default for DepthCameraConfig {
    fn default() -> Self {
        Self {
            width: 320,
            height: 240,
            hfov_deg: 58.0,
            vfov_deg: 45.0,
            min_depth_m: 0.3,
            max_depth_m: 3.5,
            pixel_stride: 1,
            axial_noise_a_m: 0.0012,
            axial_noise_b_per_m: 0.0019,
            axial_noise_z0_m: 0.4,
            quantisation_per_m: 2.85e-3,
            lateral_noise_px: 0.3,
            grazing_start_deg: 65.0,
            grazing_end_deg: 85.0,
            far_dropout_start_m: 1.8,
            far_dropout_max: 0.97,
            base_dropout: 0.01,
        }
    }
}

/// A depth camera ready to capture.
#[derive(Clone, Debug)]
pub struct DepthCamera {
    cfg: DepthCameraConfig,
    fx: f32,
    fy: f32,
}

impl DepthCamera {
    pub fn new(cfg: DepthCameraConfig) -> Self {
        let fx = 0.5 * cfg.width as f32 / (0.5 * cfg.hfov_deg.to_radians()).tan();
        let fy = 0.5 * cfg.height as f32 / (0.5 * cfg.vfov_deg.to_radians()).tan();
        Self { cfg, fx, fy }
    }

    /// Axial noise sigma (m) at depth `z_m`.
    pub fn axial_sigma_m(&self, z_m: f32) -> f32 {
        let dz = z_m - self.cfg.axial_noise_z0_m;
        self.cfg.axial_noise_a_m + self.cfg.axial_noise_b_per_m * dz * dz
    }

    /// Depth quantised to the disparity grid: steps of `c z^2`.
    pub fn quantise(&self, z_m: f32) -> f32 {
        let c = self.cfg.quantisation_per_m;
        if c <= 0.0 {
            return z_m;
        }
        // Uniform steps of c in inverse depth = steps of c z^2 in depth.
        let inv = (1.0 / (z_m * c)).round() * c;
        1.0 / inv
    }

    /// Casts one depth frame from `pose` (camera -> world) and calls `emit` with
    /// each valid point in camera coordinates (x right, y down, z forward).
    ///
    /// # Shapes
    /// At most `(width / stride) * (height / stride)` points per frame.
    pub fn capture(
        &self,
        scene: &Bvh,
        pose: &Pose,
        rng: &mut NoiseRng,
        mut emit: impl FnMut([f32; 3]),
    ) {
        let cfg = &self.cfg;
        let rot = pose.rotation.to_rotation_matrix().matrix().cast::<f32>();
        let origin = pose.translation.vector.cast::<f32>();
        let (cx, cy) = (0.5 * cfg.width as f32, 0.5 * cfg.height as f32);
        let t_max = cfg.max_depth_m * 1.6; // slant range of a corner pixel at max depth
        let (g0, g1) = (
            cfg.grazing_start_deg.to_radians().cos(),
            cfg.grazing_end_deg.to_radians().cos(),
        );
        let stride = cfg.pixel_stride.max(1);
        for v in (0..cfg.height).step_by(stride as usize) {
            for u in (0..cfg.width).step_by(stride as usize) {
                let ju = cfg.lateral_noise_px * rng.normal();
                let jv = cfg.lateral_noise_px * rng.normal();
                let dir_cam = Vector3::new(
                    (u as f32 + 0.5 + ju - cx) / self.fx,
                    (v as f32 + 0.5 + jv - cy) / self.fy,
                    1.0,
                )
                .normalize();
                let drop_draw = rng.uniform();
                let noise_draw = rng.normal();
                let ray = Ray {
                    origin,
                    dir: rot * dir_cam,
                };
                let Some(hit) = scene.cast(&ray, t_max) else {
                    continue;
                };
                let z = hit.t * dir_cam.z;
                if z < cfg.min_depth_m || z > cfg.max_depth_m {
                    continue;
                }
                let cos_inc = -ray.dir.dot(&hit.normal);
                // Grazing: smoothstep over cos(incidence) from cos(start) down to cos(end).
                let p_graze = 1.0 - smoothstep(g1, g0, cos_inc);
                let p_far =
                    cfg.far_dropout_max * smoothstep(cfg.far_dropout_start_m, cfg.max_depth_m, z);
                let p_dark = (0.25 - hit.material.reflectivity).max(0.0) * 2.0;
                let p_drop = 1.0
                    - (1.0 - cfg.base_dropout) * (1.0 - p_graze) * (1.0 - p_far) * (1.0 - p_dark);
                if drop_draw < p_drop {
                    continue;
                }
                let z_noisy = self.quantise(z + self.axial_sigma_m(z) * noise_draw);
                let p = dir_cam * (z_noisy / dir_cam.z);
                emit([p.x, p.y, p.z]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::raycast::Primitive;
    use crate::sensor::camera_pose;

    #[test]
    fn noise_model_numbers() {
        let cam = DepthCamera::new(DepthCameraConfig::default());
        assert!((cam.axial_sigma_m(0.4) - 0.0012).abs() < 1e-7);
        assert!((cam.axial_sigma_m(2.4) - (0.0012 + 0.0019 * 4.0)).abs() < 1e-6);
        // Quantisation step at 2 m is about 2.85e-3 * 4 = 1.14 cm.
        let q = cam.quantise(2.0);
        assert!((q - 2.0).abs() <= 0.0058);
        let step = cam.quantise(2.0 + 0.0114) - q;
        assert!(step.abs() > 0.005 && step.abs() < 0.017, "step {step}");
    }

    #[test]
    fn wall_at_two_metres_is_seen_at_two_metres() {
        // A wall 2 m in front of a camera looking along +x.
        let wall = Primitive::aabox([2.0, -5.0, -5.0], [2.2, 5.0, 5.0]);
        let scene = Bvh::build(vec![wall]);
        let cfg = DepthCameraConfig {
            pixel_stride: 4,
            ..Default::default()
        };
        let cam = DepthCamera::new(cfg);
        let pose = camera_pose([0.0, 0.0, 1.0], 0.0, 0.0, 0.0);
        let mut rng = NoiseRng::new(1);
        let mut zs = Vec::new();
        cam.capture(&scene, &pose, &mut rng, |p| zs.push(p[2]));
        let n = zs.len();
        assert!(n > 4000 && n <= 80 * 60, "{n} points");
        let mean = zs.iter().sum::<f32>() / n as f32;
        assert!((mean - 2.0).abs() < 0.005, "mean depth {mean}");
        assert!(zs.iter().all(|z| (z - 2.0).abs() < 0.05));
    }

    #[test]
    fn far_and_grazing_surfaces_drop_out() {
        // Floor seen at very shallow angles and a wall beyond max range.
        let floor = Primitive::aabox([-50.0, -50.0, -0.1], [50.0, 50.0, 0.0]);
        let far_wall = Primitive::aabox([6.0, -50.0, -5.0], [6.2, 50.0, 5.0]);
        let scene = Bvh::build(vec![floor, far_wall]);
        let cam = DepthCamera::new(DepthCameraConfig {
            pixel_stride: 2,
            ..Default::default()
        });
        let pose = camera_pose([0.0, 0.0, 0.3], 0.0, 0.0, 0.0);
        let mut rng = NoiseRng::new(3);
        let mut pts = Vec::new();
        cam.capture(&scene, &pose, &mut rng, |p| pts.push(p));
        // Only floor points; the floor seen from 0.3 m height within 4 m depth:
        // incidence > 85 deg beyond z = 0.3 / tan(5 deg) = 3.4 m: none there.
        assert!(!pts.is_empty());
        assert!(
            pts.iter().all(|p| p[2] < 3.45),
            "a grazing or far point survived"
        );
    }
}
