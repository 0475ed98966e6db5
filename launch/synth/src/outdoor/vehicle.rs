//! The sensor vehicle: drives the right lane of the street with a little lane
//! wobble, LiDAR 1.73 m above the road; one sweep per frame.

use super::street::{build_street, Street, StreetConfig};
use crate::seed::{derive, NoiseRng, Stream};
use crate::sensor::{lidar_pose, Lidar, LidarConfig, LidarPoint, Pose};
use d3former_common::{PointCloud, Transform};

/// LiDAR height above the road (KITTI: 1.73 m).
pub const SENSOR_HEIGHT_M: f64 = 1.73;

/// Sensor -> world pose at arc length `s_m` of sequence `index`.
pub fn vehicle_pose(street: &Street, seed: u64, index: u64, s_m: f32) -> Pose {
    let w = (derive(seed, Stream::OutdoorTrajectory, &[index]) % 1000) as f32 / 1000.0
        * std::f32::consts::TAU;
    let lane = -(0.5 * street.road_half_m).min(1.9) + 0.25 * (s_m / 37.0 + w).sin();
    let p = street.line.point(s_m, lane, 0.0);
    let yaw = street.line.heading(s_m) + 0.01 * (s_m / 11.0 + 2.0 * w).sin();
    let pitch = street.line.grade(s_m) + 0.004 * (s_m / 5.0 + w).sin();
    let roll = 0.005 * (s_m / 7.0 + 3.0 * w).sin();
    lidar_pose(
        [p[0] as f64, p[1] as f64, p[2] as f64 + SENSOR_HEIGHT_M],
        yaw as f64,
        pitch as f64,
        roll as f64,
    )
}

/// Sweep `frame` of sequence `index`, taken at arc length `s_m`.
pub fn sweep(
    street: &Street,
    lidar: &Lidar,
    seed: u64,
    index: u64,
    frame: u64,
    s_m: f32,
) -> (Pose, Vec<LidarPoint>) {
    let pose = vehicle_pose(street, seed, index, s_m);
    let mut rng = NoiseRng::new(derive(seed, Stream::OutdoorNoise, &[index, frame]));
    let pts = lidar.sweep(&street.bvh, &pose, &mut rng);
    (pose, pts)
}

/// Two sweeps with ground truth.
#[derive(Clone, Debug)]
pub struct SweepPair {
    pub source: PointCloud,
    pub target: PointCloud,
    /// Maps source points into the target frame.
    pub t_target_source: Transform,
    /// Target sensor frame -> world (z up), for pictures.
    pub world_from_target: Transform,
}

/// A quick pair for demos: sweeps `distance_m` apart on street 0 of `seed`,
/// with half the azimuth steps (about 0.3 s in release).
pub fn generate_sweep_pair(seed: u64, distance_m: f32) -> SweepPair {
    let street = build_street(seed, 0, distance_m + 1.0, &StreetConfig::default());
    let lidar = Lidar::new(LidarConfig {
        azimuth_steps: 1000,
        ..Default::default()
    });
    let ((pt, target), (ps, source)) = rayon::join(
        || sweep(&street, &lidar, seed, 0, 0, 0.0),
        || sweep(&street, &lidar, seed, 0, 1, distance_m),
    );
    let cloud = |v: Vec<LidarPoint>| PointCloud::new(v.into_iter().map(|p| p.xyz).collect());
    SweepPair {
        source: cloud(source),
        target: cloud(target),
        t_target_source: (pt.inverse() * ps).to_homogeneous(),
        world_from_target: pt.to_homogeneous(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sweep_pair_is_kitti_like() {
        let pair = generate_sweep_pair(4, 8.0);
        let n = pair.source.len();
        assert!(n > 15_000, "only {n} points");
        // Ground truth: about 8 m of forward motion.
        let t = pair.t_target_source.fixed_view::<3, 1>(0, 3).norm();
        assert!((t - 8.0).abs() < 0.5, "translation {t}");
        // Most returns within 80 m, the ground at about -1.73 m.
        let below = pair
            .source
            .points
            .iter()
            .filter(|p| (p[2] + 1.73).abs() < 0.2)
            .count();
        assert!(below > n / 10, "ground returns {below} of {n}");
    }
}
