//! A quick single indoor pair (for demos and tests): two consecutive fragments
//! of one small scene, made with fewer frames and every second pixel.

use super::fragment::{render_fragment, FragmentConfig};
use super::scene::{build_scene, IndoorSceneConfig};
use super::trajectory::{plan, TrajectoryConfig};
use crate::error::Result;
use crate::overlap::{overlap_ratio, OVERLAP_RADIUS_M};
use crate::sensor::DepthCameraConfig;
use d3former_common::geometry::KdTree3;
use d3former_common::{PointCloud, Transform};

/// A fragment pair with its ground truth.
#[derive(Clone, Debug)]
pub struct SynthPair {
    pub source: PointCloud,
    pub target: PointCloud,
    /// Maps source points into the target frame.
    pub t_target_source: Transform,
    /// Fraction of source points within 3.75 cm of a target point under the GT.
    pub overlap: f64,
    /// Target frame -> world (z up), for pictures.
    pub world_from_target: Transform,
}

/// The quick pair's fragment settings: 10 frames, every second pixel.
pub fn quick_fragment_config() -> FragmentConfig {
    FragmentConfig {
        frames: 10,
        camera: DepthCameraConfig {
            pixel_stride: 2,
            ..Default::default()
        },
        ..Default::default()
    }
}

/// Fragments 0 (target) and 1 (source) of scene 0 of `seed` (about 0.2 s in release).
pub fn generate_pair(seed: u64) -> Result<SynthPair> {
    let cfg = quick_fragment_config();
    let scene = build_scene(seed, 0, &IndoorSceneConfig::default());
    let traj = plan(
        &scene,
        seed,
        0,
        2.0 * cfg.length_m,
        &TrajectoryConfig::default(),
    );
    let (target, source) = rayon::join(
        || render_fragment(&scene, &traj, seed, 0, 0, &cfg),
        || render_fragment(&scene, &traj, seed, 0, 1, &cfg),
    );
    let (target, source) = (target?, source?);
    let t_target_source = (target.pose.inverse() * source.pose).to_homogeneous();
    let tree = KdTree3::new(&target.cloud.points)?;
    let overlap = overlap_ratio(
        &tree,
        &source.cloud.points,
        &t_target_source,
        OVERLAP_RADIUS_M,
    );
    Ok(SynthPair {
        source: source.cloud,
        target: target.cloud,
        t_target_source,
        overlap,
        world_from_target: target.pose.to_homogeneous(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quick_pair_is_deterministic_and_overlapping() {
        let a = generate_pair(5).unwrap();
        let b = generate_pair(5).unwrap();
        assert_eq!(a.source, b.source);
        assert_eq!(a.t_target_source, b.t_target_source);
        assert!(
            a.source.len() > 2000 && a.target.len() > 2000,
            "{} {}",
            a.source.len(),
            a.target.len()
        );
        assert!(a.overlap > 0.1, "overlap {}", a.overlap);
        // The GT is not the identity: the fragments are in their own camera frames.
        assert!((a.t_target_source - Transform::identity()).norm() > 0.05);
    }
}
