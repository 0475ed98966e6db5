//! The training config: every number of a run besides the model's, saved as the run's
//! `train_config.toml`.
//!
//! The defaults live in one TOML per dataset family, `configs/train/threedmatch.toml` and
//! `configs/train/kitti.toml` (embedded here), each listing every key. A config file (a
//! `--train-config` file, a run's saved `train_config.toml`) is read over the defaults of
//! its family: the keys it names replace the defaults', the rest stay, so a partial KITTI
//! file keeps KITTI's radii. The family is the file's `data.layout` where it names one,
//! else the dataset folder's.

use std::path::Path;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use super::data::{DataConfig, Layout};
use super::forward::LossConfig;
use super::optim::OptimConfig;

const THREEDMATCH_TOML: &str = include_str!("../../../configs/train/threedmatch.toml");
const KITTI_TOML: &str = include_str!("../../../configs/train/kitti.toml");

/// The D3Former recipe's two phases.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Phase {
    /// Model [A]: FEDL attention and saliency filtering off.
    Baseline,
    /// Model [D]: both on, segmentation by the baseline's frozen backbone.
    Full,
}

/// Which backbone's saliency drives FEDL's segmentation in phase `full`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SegmentWith {
    /// The frozen phase-1 backbone (`init.safetensors`), D3Former's recipe.
    #[default]
    Frozen,
    /// The model's own backbone, as inference does (see [`Segmenter::Own`]).
    Own,
}

/// Everything a run needs besides the model config (saved as `train_config.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub phase: Phase,
    pub seed: u64,
    /// Total steps of the run (one pair each).
    pub steps: u64,
    /// Log a line every this many steps.
    pub log_every: u64,
    /// Validate every this many steps (0 = only at the end).
    pub val_every: u64,
    /// Validation pairs (the first of the val split).
    pub val_pairs: usize,
    /// Checkpoint interval in seconds.
    pub checkpoint_every_s: f64,
    /// Keep the model of every this many steps as `snapshots/step-NNNNNN.safetensors`
    /// (0 = none): the candidates of a selection rule.
    pub snapshot_every: u64,
    /// Phase `full`: where the segmentation comes from.
    pub segment_with: SegmentWith,
    /// Also validate with every val pair's source turned by a seeded uniform rotation
    /// (RotatedMatch), logged as `val_rotated`.
    pub val_rotated: bool,
    pub optim: OptimConfig,
    pub loss: LossConfig,
    pub data: DataConfig,
}

impl TrainConfig {
    /// The defaults of a dataset family (`configs/train/<family>.toml`).
    pub fn defaults(layout: Layout) -> Result<Self> {
        Self::from_toml("", layout, Path::new("(defaults)"))
    }

    /// `text` (TOML) over the defaults of its family: the layout `text`'s `data.layout`
    /// names, else `layout` (an error when that is `None` too). `origin` names the text in
    /// errors.
    pub fn from_toml(text: &str, layout: impl Into<Option<Layout>>, origin: &Path) -> Result<Self> {
        let over: toml::Table =
            toml::from_str(text).with_context(|| format!("parsing {}", origin.display()))?;
        let layout = match over.get("data").and_then(|d| d.get("layout")) {
            Some(v) => v
                .clone()
                .try_into::<Layout>()
                .with_context(|| format!("{}: data.layout", origin.display()))?,
            None => layout.into().with_context(|| {
                format!(
                    "{} names no data.layout and the dataset's is unknown",
                    origin.display()
                )
            })?,
        };
        let (name, defaults) = match layout {
            Layout::ThreeDMatch => ("configs/train/threedmatch.toml", THREEDMATCH_TOML),
            Layout::Kitti => ("configs/train/kitti.toml", KITTI_TOML),
        };
        let mut table: toml::Table =
            toml::from_str(defaults).with_context(|| format!("parsing the embedded {name}"))?;
        overlay(&mut table, over);
        toml::Value::Table(table)
            .try_into()
            .with_context(|| format!("{} (read over {name})", origin.display()))
    }

    /// [`Self::from_toml`] of a file.
    pub fn load(path: &Path, layout: impl Into<Option<Layout>>) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::from_toml(&text, layout, path)
    }
}

/// Writes `over` into `base`: tables merge key by key, any other value replaces.
fn overlay(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => overlay(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_families_parse_and_differ_where_kitti_differs() {
        let indoor = TrainConfig::defaults(Layout::ThreeDMatch).unwrap();
        let outdoor = TrainConfig::defaults(Layout::Kitti).unwrap();
        assert_eq!(indoor.data.layout, Layout::ThreeDMatch);
        assert_eq!(outdoor.data.layout, Layout::Kitti);
        assert_eq!(indoor.loss.matching_radius_m, 0.05);
        assert_eq!(outdoor.loss.matching_radius_m, 0.6);
        assert_eq!(indoor.loss.circle.log_scale, 24.0);
        assert_eq!(outdoor.loss.circle.log_scale, 40.0);
        assert_eq!((outdoor.data.scale_min, outdoor.data.scale_max), (0.8, 1.2));
        assert_eq!(indoor.optim, outdoor.optim);
    }

    #[test]
    fn a_partial_file_keeps_its_family_s_other_defaults() {
        let text = "steps = 5\n[data]\nlayout = \"kitti\"\n[loss.circle]\nlog_scale = 30.0\n";
        let cfg = TrainConfig::from_toml(text, Layout::ThreeDMatch, Path::new("t.toml")).unwrap();
        let kitti = TrainConfig::defaults(Layout::Kitti).unwrap();
        assert_eq!(cfg.steps, 5);
        assert_eq!(cfg.loss.circle.log_scale, 30.0);
        assert_eq!(
            cfg.loss.circle.positive_margin,
            kitti.loss.circle.positive_margin
        );
        assert_eq!(cfg.loss.matching_radius_m, 0.6);
        assert_eq!(cfg.data, kitti.data);
        // Without data.layout the caller's family applies.
        let cfg = TrainConfig::from_toml("steps = 5", Layout::Kitti, Path::new("t.toml")).unwrap();
        assert_eq!(cfg.loss, kitti.loss);
    }

    #[test]
    fn unknown_keys_and_bad_values_name_the_file() {
        for text in [
            "stpes = 5",
            "[loss]\nmatching_radius_m = \"far\"",
            "[data]\nlayout = 3",
        ] {
            let err = TrainConfig::from_toml(text, Layout::ThreeDMatch, Path::new("bad.toml"))
                .unwrap_err();
            assert!(format!("{err:#}").contains("bad.toml"), "{err:#}");
        }
    }

    /// Every recipe in `configs/train/` and every committed run's saved config reads, each
    /// in its own family.
    #[test]
    fn the_committed_configs_read() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let mut files: Vec<_> = std::fs::read_dir(root.join("configs/train"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        for run in std::fs::read_dir(root.join("runs")).unwrap() {
            files.push(run.unwrap().path().join("train_config.toml"));
        }
        assert!(files.len() >= 9, "{files:?}");
        for f in files {
            let cfg = TrainConfig::load(&f, Layout::ThreeDMatch).unwrap();
            let outdoor = f.to_string_lossy().contains("outdoor") || f.ends_with("kitti.toml");
            let want = if outdoor {
                Layout::Kitti
            } else {
                Layout::ThreeDMatch
            };
            assert_eq!(cfg.data.layout, want, "{}", f.display());
        }
    }

    #[test]
    fn a_saved_config_reads_back_to_itself() {
        let cfg = TrainConfig::defaults(Layout::Kitti).unwrap();
        let text = toml::to_string(&cfg).unwrap();
        let back = TrainConfig::from_toml(&text, Layout::ThreeDMatch, Path::new("t")).unwrap();
        assert_eq!(back, cfg);
        // A saved config names its family, so it reads with the dataset's layout unknown
        // (a resumed run's); a file that names none then fails, naming itself.
        assert_eq!(
            TrainConfig::from_toml(&text, None, Path::new("t")).unwrap(),
            cfg
        );
        let err = TrainConfig::from_toml("steps = 5", None, Path::new("p.toml")).unwrap_err();
        assert!(
            format!("{err:#}").contains("p.toml names no data.layout"),
            "{err:#}"
        );
    }
}
