//! FPFH configuration.

use d3former_common::geometry::NormalOrientation;
use serde::{Deserialize, Serialize};

use crate::FpfhError;

/// FPFH + matching parameters for a voxel size `v`.
///
/// Defaults (Open3D's global-registration tutorial): normals from at most 30
/// neighbours within `2 v`, features from at most 100 neighbours within `5 v`,
/// mutual nearest neighbours; normal signs from the local geometry (see
/// [`FpfhConfig::normal_orientation`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FpfhConfig {
    /// The clouds are voxelised at this size first.
    pub voxel_size_m: f32,
    /// Normal radius = `normal_radius_factor * voxel_size_m` (default 2).
    pub normal_radius_factor: f32,
    /// Feature radius = `feature_radius_factor * voxel_size_m` (default 5).
    pub feature_radius_factor: f32,
    /// Default 30.
    pub max_nn_normal: usize,
    /// Default 100.
    pub max_nn_feature: usize,
    /// Keep only mutual nearest neighbours (default true). When fewer than 3 are
    /// mutual, the one-way source -> target matches are returned instead (as Open3D).
    pub mutual: bool,
    /// Normal sign convention. Default [`NormalOrientation::LocalConvex`]: independent of
    /// the clouds' frame. Orienting towards the coordinate origin (the sensor, while a scan
    /// is in its own frame) made the descriptors change when a cloud was turned: on the real
    /// 3DMatch pair 7 of the 24 turns of `bench rotation` failed, none with `LocalConvex`.
    /// Where the sensor position is known, `TowardsViewpoint` uses it and does better on
    /// upright pairs (synthetic 3DMatch-like test pairs: RR 0.593 vs 0.474, README).
    pub normal_orientation: NormalOrientation,
}

impl Default for FpfhConfig {
    fn default() -> Self {
        Self::indoor(0.05)
    }
}

impl FpfhConfig {
    /// The defaults above at voxel size `voxel_size_m`.
    pub fn indoor(voxel_size_m: f32) -> Self {
        Self {
            voxel_size_m,
            normal_radius_factor: 2.0,
            feature_radius_factor: 5.0,
            max_nn_normal: 30,
            max_nn_feature: 100,
            mutual: true,
            normal_orientation: NormalOrientation::LocalConvex,
        }
    }

    pub fn normal_radius_m(&self) -> f32 {
        self.normal_radius_factor * self.voxel_size_m
    }

    pub fn feature_radius_m(&self) -> f32 {
        self.feature_radius_factor * self.voxel_size_m
    }

    pub fn validate(&self) -> Result<(), FpfhError> {
        let bad = |reason: String| Err(FpfhError::InvalidConfig { reason });
        if !(self.voxel_size_m > 0.0 && self.voxel_size_m.is_finite()) {
            return bad(format!(
                "voxel_size_m must be positive and finite, got {}",
                self.voxel_size_m
            ));
        }
        for (name, f) in [
            ("normal", self.normal_radius_factor),
            ("feature", self.feature_radius_factor),
        ] {
            if !(f > 0.0 && f.is_finite()) {
                return bad(format!(
                    "{name}_radius_factor must be positive and finite, got {f}"
                ));
            }
        }
        if self.max_nn_normal < 3 || self.max_nn_feature < 2 {
            return bad(format!(
                "need max_nn_normal >= 3 and max_nn_feature >= 2, got {} and {}",
                self.max_nn_normal, self.max_nn_feature
            ));
        }
        Ok(())
    }
}
