//! `ModelConfig`: one preset = backbone (with its pyramid) + FEDL + RKDL +
//! preprocessing limits. The four presets live in `configs/*.toml` and are
//! embedded in the binary.

use std::path::Path;

use d3former_backbone::BackboneConfig;
use d3former_common::geometry::PyramidConfig;
use d3former_fedl::FedlConfig;
use d3former_rkdl::RkdlConfig;
use serde::{Deserialize, Serialize};

use super::ModelError;

/// A named preset: its TOML in `configs/` (the one place its numbers are written), compiled
/// into the binary, and the weights the binary embeds for it (`models/<name>/`), if any.
#[derive(Clone, Copy, Debug)]
pub struct Preset {
    pub name: &'static str,
    /// The TOML's path in the repository.
    pub file: &'static str,
    pub toml: &'static str,
}

/// A registry row for the preset `configs/<name>.toml`: the path is written once.
macro_rules! preset {
    ($name:literal) => {
        Preset {
            name: $name,
            file: concat!("configs/", $name, ".toml"),
            toml: include_str!(concat!("../../../configs/", $name, ".toml")),
        }
    };
}

/// The registry of presets: every lookup by name goes through this table.
pub const PRESETS: &[Preset] = &[
    preset!("3dmatch"),
    preset!("kitti"),
    preset!("indoor-small"),
    preset!("indoor-small-cyl"),
    preset!("outdoor-small"),
    preset!("outdoor-small-cyl"),
];

/// Weights embedded by `build.rs`: `(preset name, safetensors bytes, sha256 from the MODEL_CARD)`
/// for every `models/<name>/model.safetensors` of the repository.
mod embedded {
    include!(concat!(env!("OUT_DIR"), "/embedded_models.rs"));
}

impl Preset {
    /// The preset called `name`.
    pub fn named(name: &str) -> Option<&'static Preset> {
        PRESETS.iter().find(|p| p.name == name)
    }

    /// The weights the binary embeds for this preset and the sha256 its MODEL_CARD records.
    pub fn embedded_weights(&self) -> Option<(&'static [u8], &'static str)> {
        embedded::MODELS
            .iter()
            .find(|(name, _, _)| *name == self.name)
            .map(|&(_, bytes, sha256)| (bytes, sha256))
    }
}

/// A whole learned model's configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    pub name: String,
    /// At most this many voxelised input points per cloud (seeded subsample
    /// above it); `None` = no limit.
    #[serde(default)]
    pub point_limit: Option<usize>,
    /// Seed of the point-limit subsample (and of the superpoint budget's first pick).
    #[serde(default)]
    pub subsample_seed: u64,
    /// At most this many superpoints per cloud go on to FEDL / RKDL (farthest-point
    /// sample, see `learned::superpoint_budget`); `None` = no budget.
    #[serde(default)]
    pub max_superpoints: Option<usize>,
    /// The KPConv-FPN and its pyramid (`backbone.pyramid`).
    pub backbone: BackboneConfig,
    pub fedl: FedlConfig,
    pub rkdl: RkdlConfig,
}

impl ModelConfig {
    /// A named preset (one of [`PRESETS`]).
    pub fn preset(name: &str) -> Result<Self, ModelError> {
        let preset = Preset::named(name).ok_or_else(|| ModelError::UnknownPreset {
            name: name.to_string(),
        })?;
        Self::from_toml(preset.toml, preset.file)
    }

    /// A preset name or a path to a TOML file.
    pub fn load(name_or_path: &str) -> Result<Self, ModelError> {
        if Preset::named(name_or_path).is_some() {
            return Self::preset(name_or_path);
        }
        let path = Path::new(name_or_path);
        if !path.exists() {
            return Err(ModelError::UnknownPreset {
                name: name_or_path.to_string(),
            });
        }
        let text = std::fs::read_to_string(path).map_err(|e| ModelError::ConfigParse {
            origin: path.display().to_string(),
            msg: e.to_string(),
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Parses and validates; `origin` names the source in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ModelError> {
        let cfg: Self = toml::from_str(text).map_err(|e| ModelError::ConfigParse {
            origin: origin.to_string(),
            msg: e.to_string(),
        })?;
        cfg.validate().map_err(|e| ModelError::InvalidConfig {
            origin: origin.to_string(),
            source: Box::new(e),
        })?;
        Ok(cfg)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// The preprocessing pyramid.
    pub fn pyramid(&self) -> &PyramidConfig {
        &self.backbone.pyramid
    }

    /// Cross-checks the parts: widths must chain backbone -> FEDL -> RKDL.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |reason: String| {
            Err(ModelError::Config {
                name: self.name.clone(),
                reason,
            })
        };
        self.backbone.validate()?;
        self.fedl.validate()?;
        self.rkdl.validate()?;
        if self.fedl.input_dim != self.backbone.superpoint_dim() {
            return bad(format!(
                "fedl.input_dim {} != backbone superpoint width {}",
                self.fedl.input_dim,
                self.backbone.superpoint_dim()
            ));
        }
        if self.point_limit == Some(0) {
            return bad("point_limit must be positive".into());
        }
        if self.max_superpoints == Some(0) {
            return bad("max_superpoints must be positive".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_parse_and_match_the_stage_presets() {
        for p in PRESETS {
            let c = ModelConfig::preset(p.name).unwrap();
            assert_eq!(c.name, p.name);
            let on_disk = format!("{}/../../{}", env!("CARGO_MANIFEST_DIR"), p.file);
            assert_eq!(
                std::fs::read_to_string(&on_disk).unwrap(),
                p.toml,
                "{on_disk}"
            );
            let back = ModelConfig::from_toml(&c.to_toml(), "round trip").unwrap();
            assert_eq!(back, c);
        }
        // The 3DMatch preset is the stage crates' defaults (GeoTransformer's numbers).
        let m = ModelConfig::preset("3dmatch").unwrap();
        assert_eq!(m.backbone, BackboneConfig::default());
        assert_eq!(m.fedl, FedlConfig::default());
        assert_eq!(m.rkdl, RkdlConfig::default());
        assert!(matches!(
            ModelConfig::preset("nope"),
            Err(ModelError::UnknownPreset { .. })
        ));
    }

    #[test]
    fn every_embedded_model_is_a_registered_preset_and_the_small_ones_are_embedded() {
        for (name, bytes, sha256) in embedded::MODELS {
            assert!(Preset::named(name).is_some(), "models/{name} is no preset");
            assert!(!bytes.is_empty() && sha256.len() == 64, "{name}");
        }
        for name in [
            "indoor-small",
            "indoor-small-cyl",
            "outdoor-small",
            "outdoor-small-cyl",
        ] {
            assert!(
                Preset::named(name).unwrap().embedded_weights().is_some(),
                "{name}"
            );
        }
        assert!(Preset::named("3dmatch")
            .unwrap()
            .embedded_weights()
            .is_none());
    }

    #[test]
    fn width_mismatch_is_reported() {
        let text = PRESETS[0]
            .toml
            .replace("input_dim = 1024", "input_dim = 512");
        let err = ModelConfig::from_toml(&text, "my.toml").unwrap_err();
        assert!(
            matches!(&err, ModelError::InvalidConfig { source, .. } if matches!(**source, ModelError::Config { .. })),
            "{err}"
        );
        // The error names the file (found by the `configs` fuzz target: it did not).
        let text = PRESETS[0]
            .toml
            .replace("salient_fraction = 0.35", "salient_fraction = 1.35");
        let err = ModelConfig::from_toml(&text, "my.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("my.toml: ") && err.contains("salient_fraction"),
            "{err}"
        );
        let text = PRESETS[0].toml.replace("samples = 5000", "samples = 77");
        assert!(ModelConfig::from_toml(&text, "t").is_err());
    }
}
