//! A spinning multi-beam LiDAR (HDL-64-like): beams spread linearly in
//! elevation, a full turn of azimuth steps, Gaussian range noise, dropouts by
//! incidence, reflectivity and range, and pass-through of porous surfaces.

use super::{smoothstep, Pose};
use crate::raycast::{Bvh, Ray};
use crate::seed::NoiseRng;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// LiDAR model. Defaults: 64 beams, +2 to -24.8 deg, 2000 azimuth steps, 80 m.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LidarConfig {
    pub beams: u32,
    pub elevation_max_deg: f32,
    pub elevation_min_deg: f32,
    pub azimuth_steps: u32,
    pub min_range_m: f32,
    pub max_range_m: f32,
    /// Gaussian range noise sigma (0.02 m).
    pub range_noise_m: f32,
    /// Angular jitter sigma of each beam (0.02 deg).
    pub angle_noise_deg: f32,
    /// Drop probability everywhere (0.03).
    pub base_dropout: f32,
    /// Returns weaker than this (reflectivity * cos(incidence) * (r0 / r)^2
    /// with r0 = 20 m, clamped to 1) are lost.
    pub min_intensity: f32,
    /// At most this many pass-throughs of porous surfaces per ray (3).
    pub max_pass_through: u32,
}

impl Default for LidarConfig {
    fn default() -> Self {
        Self {
            beams: 64,
            elevation_max_deg: 2.0,
            elevation_min_deg: -24.8,
            azimuth_steps: 2000,
            min_range_m: 2.0,
            max_range_m: 80.0,
            range_noise_m: 0.02,
            angle_noise_deg: 0.02,
            base_dropout: 0.03,
            min_intensity: 0.004,
            max_pass_through: 3,
        }
    }
}

/// One return, in sensor coordinates (x forward, y left, z up), intensity in [0, 1].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LidarPoint {
    pub xyz: [f32; 3],
    pub intensity: f32,
}

#[derive(Clone, Debug)]
pub struct Lidar {
    cfg: LidarConfig,
}

impl Lidar {
    pub fn new(cfg: LidarConfig) -> Self {
        Self { cfg }
    }

    /// One full sweep from `pose` (sensor -> world), azimuth-major order.
    ///
    /// # Shapes
    /// At most `beams * azimuth_steps` returns.
    pub fn sweep(&self, scene: &Bvh, pose: &Pose, rng: &mut NoiseRng) -> Vec<LidarPoint> {
        let cfg = &self.cfg;
        let rot = pose.rotation.to_rotation_matrix().matrix().cast::<f32>();
        let origin = pose.translation.vector.cast::<f32>();
        let beams = cfg.beams.max(1);
        let d_el = if beams > 1 {
            (cfg.elevation_max_deg - cfg.elevation_min_deg) / (beams - 1) as f32
        } else {
            0.0
        };
        let mut out = Vec::with_capacity((beams * cfg.azimuth_steps) as usize / 2);
        for a in 0..cfg.azimuth_steps {
            let az0 = std::f32::consts::TAU * a as f32 / cfg.azimuth_steps as f32;
            for b in 0..beams {
                let el = (cfg.elevation_max_deg - d_el * b as f32
                    + cfg.angle_noise_deg * rng.normal())
                .to_radians();
                let az = az0 + cfg.angle_noise_deg.to_radians() * rng.normal();
                let dir_s = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
                let drop_draw = rng.uniform();
                let noise_draw = rng.normal();
                if let Some(p) = self.trace(scene, origin, rot * dir_s, rng) {
                    if drop_draw < cfg.base_dropout || p.1 < cfg.min_intensity {
                        continue;
                    }
                    let r = p.0 + cfg.range_noise_m * noise_draw;
                    if r < cfg.min_range_m || r > cfg.max_range_m {
                        continue;
                    }
                    let q = dir_s * r;
                    out.push(LidarPoint {
                        xyz: [q.x, q.y, q.z],
                        intensity: p.1,
                    });
                }
            }
        }
        out
    }

    /// Range and intensity of the first non-passed surface along `dir` (world).
    fn trace(
        &self,
        scene: &Bvh,
        origin: Vector3<f32>,
        dir: Vector3<f32>,
        rng: &mut NoiseRng,
    ) -> Option<(f32, f32)> {
        let mut start = 0.0f32;
        for _ in 0..=self.cfg.max_pass_through {
            let ray = Ray {
                origin: origin + dir * start,
                dir,
            };
            let hit = scene.cast(&ray, self.cfg.max_range_m - start)?;
            let range = start + hit.t;
            if hit.material.porosity > 0.0 && rng.uniform() < hit.material.porosity {
                start = range + 0.05; // skip through the porous layer
                continue;
            }
            let cos_inc = (-dir.dot(&hit.normal)).max(0.0);
            let falloff = (20.0 / range.max(1.0)).powi(2).min(1.0);
            let intensity = (hit.material.reflectivity * cos_inc.sqrt() * falloff).clamp(0.0, 1.0);
            // Strongly grazing returns are lost regardless of intensity.
            if smoothstep(0.02, 0.08, cos_inc) < rng.uniform() {
                return None;
            }
            return Some((range, intensity));
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::raycast::{Material, Primitive};
    use crate::sensor::lidar_pose;

    #[test]
    fn ground_ring_at_expected_range() {
        // Flat ground, sensor at 1.73 m: the lowest beam (-24.8 deg) hits at
        // range 1.73 / sin(24.8 deg) = 4.12 m.
        let ground = Primitive::aabox([-100.0, -100.0, -0.2], [100.0, 100.0, 0.0]);
        let scene = Bvh::build(vec![ground]);
        let cfg = LidarConfig {
            azimuth_steps: 360,
            base_dropout: 0.0,
            angle_noise_deg: 0.0,
            ..Default::default()
        };
        let lidar = Lidar::new(cfg);
        let pose = lidar_pose([0.0, 0.0, 1.73], 0.3, 0.0, 0.0);
        let pts = lidar.sweep(&scene, &pose, &mut NoiseRng::new(5));
        assert!(!pts.is_empty());
        let lowest: Vec<f32> = pts
            .iter()
            .filter(|p| {
                let r = (p.xyz[0].powi(2) + p.xyz[1].powi(2) + p.xyz[2].powi(2)).sqrt();
                (p.xyz[2] / r + 24.8f32.to_radians().sin()).abs() < 1e-3
            })
            .map(|p| (p.xyz[0].powi(2) + p.xyz[1].powi(2) + p.xyz[2].powi(2)).sqrt())
            .collect();
        assert!(lowest.len() > 300, "{}", lowest.len());
        let mean = lowest.iter().sum::<f32>() / lowest.len() as f32;
        assert!(
            (mean - 1.73 / 24.8f32.to_radians().sin()).abs() < 0.01,
            "mean {mean}"
        );
        // Every point lies on the ground (z = -1.73 in the sensor frame) within noise.
        assert!(pts.iter().all(|p| (p.xyz[2] + 1.73).abs() < 0.1));
        // Upward beams see nothing.
        assert!(pts.iter().all(|p| p.xyz[2] < 0.0));
    }

    #[test]
    fn fully_porous_surface_is_invisible() {
        let screen = Primitive::aabox([5.0, -50.0, -50.0], [5.1, 50.0, 50.0])
            .with_material(Material::new(0.5, 1.0));
        let wall = Primitive::aabox([10.0, -50.0, -50.0], [10.1, 50.0, 50.0]);
        let scene = Bvh::build(vec![screen, wall]);
        let cfg = LidarConfig {
            azimuth_steps: 100,
            base_dropout: 0.0,
            ..Default::default()
        };
        let pts = Lidar::new(cfg).sweep(
            &scene,
            &lidar_pose([0.0; 3], 0.0, 0.0, 0.0),
            &mut NoiseRng::new(1),
        );
        assert!(!pts.is_empty());
        assert!(pts.iter().all(|p| p.xyz[0] > 9.5));
    }
}
