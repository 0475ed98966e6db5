//! Backbone configuration: GeoTransformer's 3DMatch numbers as the default, the named
//! presets read from the model config TOMLs in `configs/`.

use d3former_common::geometry::PyramidConfig;
use serde::{Deserialize, Serialize};

use crate::error::{BackboneError, Result};

/// KPConv-FPN hyper-parameters (docs/method.md §4-5). Defaults are GeoTransformer's 3DMatch
/// backbone.
///
/// Level `l` (0-based, finest first) has radius `init_radius * 2^l` and its encoder
/// output width is `init_dim * 2^(l+1)`; the superpoints are the coarsest level (width
/// `init_dim * 2^num_stages`), the dense features live on `dense_level`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BackboneConfig {
    /// Input feature width (a constant 1 per point). Default 1.
    pub input_dim: usize,
    /// Width of the first KPConv. Default 64.
    pub init_dim: usize,
    /// Width of the dense output features. Default 256.
    pub output_dim: usize,
    /// Kernel points per KPConv (only the built-in 15-point disposition). Default 15.
    pub kernel_size: usize,
    /// GroupNorm groups. Default 32.
    pub group_norm: usize,
    /// Pyramid level carrying the dense output (GeoTransformer: 1). Default 1.
    pub dense_level: usize,
    /// Stages, voxel size, radius, sigma, neighbour limits. Default `PyramidConfig::threedmatch()`.
    pub pyramid: PyramidConfig,
    /// The frame the kernel points live in. Default `global` (KPConv as published).
    pub kernel_frame: KernelFrame,
}

/// Where a KPConv's kernel points are placed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum KernelFrame {
    /// In the cloud's coordinates, as Thomas et al. and GeoTransformer: the features turn
    /// with the cloud.
    #[default]
    Global,
    /// In each query's local reference frame (`d3former_common::geometry::local_frame`):
    /// the features do not depend on the cloud's rotation, up to sampling.
    Local,
    /// In cylindrical coordinates about each query's local normal
    /// (`d3former_common::geometry::to_cylinder`): rotation independent like `local`, and
    /// the in-plane axes, unstable on near-flat real surfaces, do not enter.
    Cylindrical,
}

/// GeoTransformer's 3DMatch backbone: 4 stages, 0.025 m, 64 -> 1024, dense 256-d at
/// 0.05 m, about 6.0 M parameters. The named presets (this one included, as
/// `configs/3dmatch.toml`) are the model config TOMLs in `configs/`, read by
/// [`BackboneConfig::from_model_toml`]; no preset is written in Rust.
impl Default for BackboneConfig {
    fn default() -> Self {
        Self {
            input_dim: 1,
            init_dim: 64,
            output_dim: 256,
            kernel_size: 15,
            group_norm: 32,
            dense_level: 1,
            pyramid: PyramidConfig::threedmatch(),
            kernel_frame: KernelFrame::Global,
        }
    }
}

impl BackboneConfig {
    /// The `[backbone]` table of a model config TOML (`configs/<preset>.toml`), validated;
    /// `origin` names the text in errors.
    pub fn from_model_toml(text: &str, origin: &str) -> Result<Self> {
        #[derive(Deserialize)]
        struct Model {
            backbone: BackboneConfig,
        }
        // The model's other tables (`fedl`, `rkdl`, ...) are not this crate's to check.
        let cfg = toml::from_str::<Model>(text)
            .map_err(|e| BackboneError::Config(format!("{origin}: {e}")))?
            .backbone;
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn num_stages(&self) -> usize {
        self.pyramid.num_stages
    }

    /// Encoder output width of level `l`: `init_dim * 2^(l+1)`.
    pub fn level_dim(&self, level: usize) -> usize {
        self.init_dim << (level + 1)
    }

    /// Width of the superpoint (coarsest-level) features.
    pub fn superpoint_dim(&self) -> usize {
        self.level_dim(self.num_stages() - 1)
    }

    /// KPConv radius of level `l` in metres.
    pub fn radius_m(&self, level: usize) -> f64 {
        self.pyramid.init_radius as f64 * (1u64 << level) as f64
    }

    /// Kernel influence sigma of level `l` in metres.
    pub fn sigma_m(&self, level: usize) -> f64 {
        self.pyramid.init_sigma as f64 * (1u64 << level) as f64
    }

    /// Checks that the numbers can build a model.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(BackboneError::Config(m));
        let s = self.num_stages();
        if !(2..=8).contains(&s) {
            return bad(format!("num_stages {s} outside 2..=8"));
        }
        if self.dense_level + 1 >= s {
            return bad(format!(
                "dense_level {} must be below the superpoint level {}",
                self.dense_level,
                s - 1
            ));
        }
        if self.pyramid.neighbor_limits.len() != s {
            return bad(format!(
                "{} neighbour limits for {s} stages",
                self.pyramid.neighbor_limits.len()
            ));
        }
        if self.input_dim == 0 || self.output_dim == 0 || self.init_dim < 2 || self.group_norm == 0
        {
            return bad("zero width or group count".into());
        }
        // The narrowest normalised width is the first residual block's mid width init_dim / 2.
        if !(self.init_dim / 2).is_multiple_of(self.group_norm) || !self.init_dim.is_multiple_of(2)
        {
            return bad(format!(
                "init_dim / 2 = {} not divisible by group_norm {}",
                self.init_dim / 2,
                self.group_norm
            ));
        }
        if self.kernel_size != 15 {
            return bad(format!(
                "kernel_size {} (only 15 is built in)",
                self.kernel_size
            ));
        }
        if !(self.pyramid.init_radius > 0.0 && self.pyramid.init_sigma > 0.0) {
            return bad("radius and sigma must be positive".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_widths_follow_geotransformer() {
        for name in [
            "3dmatch",
            "kitti",
            "indoor-small",
            "indoor-small-cyl",
            "outdoor-small",
            "outdoor-small-cyl",
        ] {
            crate::test_preset(name).validate().unwrap();
        }
        assert_eq!(crate::test_preset("3dmatch"), BackboneConfig::default());
        assert_eq!(BackboneConfig::default().superpoint_dim(), 1024);
        assert_eq!(crate::test_preset("kitti").superpoint_dim(), 2048);
        assert_eq!(crate::test_preset("indoor-small").superpoint_dim(), 256);
        assert!((crate::test_preset("kitti").radius_m(1) - 2.55).abs() < 1e-6);
        let err = BackboneConfig::from_model_toml("[backbone]\ngroup_norm = 7\n", "x.toml");
        assert!(err.is_err());
        let err = BackboneConfig::from_model_toml("[backbone]\nnope = 1\n", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("x.toml") && err.contains("nope"), "{err}");
    }

    #[test]
    fn toml_round_trip_and_defaults() {
        let cfg: BackboneConfig = toml::from_str("init_dim = 32\ngroup_norm = 16").unwrap();
        assert_eq!(cfg.init_dim, 32);
        assert_eq!(cfg.pyramid, PyramidConfig::threedmatch());
        let kitti = crate::test_preset("kitti");
        let text = toml::to_string(&kitti).unwrap();
        assert_eq!(toml::from_str::<BackboneConfig>(&text).unwrap(), kitti);
        let bad = BackboneConfig {
            group_norm: 7,
            ..BackboneConfig::default()
        };
        assert!(bad.validate().is_err());
    }
}
