//! In-process registration: two clouds in, `T_target_source` out.
//!
//! The same per-stage functions run here in one process and in the multi-process
//! pipeline (`launch/src/pipeline`), so both give the same transform bit for bit.
//!
//! Stages of the classical path (`--method fpfh`): `describe` (voxel grid, normals,
//! FPFH; once per cloud) -> `match` (mutual nearest neighbours in feature space) ->
//! `pose` (the chosen estimator).

use std::fmt;
use std::str::FromStr;
use std::time::Instant;

use anyhow::Context;
use d3former_common::{Correspondences, PointCloud};
use d3former_fpfh::{Described, Fpfh, FpfhConfig};
use d3former_pose::{Estimator, EstimatorConfig, RegistrationResult};
use serde::Serialize;

use crate::exit::RegistrationFailed;

/// Which correspondence front end runs before the pose estimator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// The learned D3Former model (backbone, FEDL, RKDL).
    Learned,
    /// FPFH descriptors + mutual nearest neighbours (the classical baseline).
    Fpfh,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::Learned => "learned",
            Method::Fpfh => "fpfh",
        }
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Method {
    type Err = anyhow::Error;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "learned" => Ok(Method::Learned),
            "fpfh" => Ok(Method::Fpfh),
            _ => anyhow::bail!("unknown method {s:?} (expected learned or fpfh)"),
        }
    }
}

/// Indoor (RGB-D fragments, metres-scale rooms) or outdoor (LiDAR sweeps) defaults.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Scene {
    Indoor,
    Outdoor,
}

impl Scene {
    /// Guesses the scene kind from the clouds' extent: LiDAR sweeps span tens of metres.
    pub fn detect(a: &PointCloud, b: &PointCloud) -> Scene {
        let diag = |c: &PointCloud| {
            c.bounds().map_or(0.0, |(lo, hi)| {
                let d: f32 = (0..3).map(|i| (hi[i] - lo[i]).powi(2)).sum();
                d.sqrt()
            })
        };
        if diag(a).max(diag(b)) > 30.0 {
            Scene::Outdoor
        } else {
            Scene::Indoor
        }
    }

    /// Default FPFH voxel size: 5 cm indoors (Open3D's tutorial size), 30 cm outdoors.
    pub fn fpfh_voxel_size_m(self) -> f32 {
        match self {
            Scene::Indoor => 0.05,
            Scene::Outdoor => 0.3,
        }
    }

    pub fn estimator_config(self) -> EstimatorConfig {
        match self {
            Scene::Indoor => EstimatorConfig::indoor(),
            Scene::Outdoor => EstimatorConfig::outdoor(),
        }
    }
}

/// Everything that selects how a pair is registered.
#[derive(Clone, Debug)]
pub struct RegisterOptions {
    pub method: Method,
    pub estimator: Estimator,
    /// `None`: detected from the clouds' extent.
    pub scene: Option<Scene>,
    /// FPFH voxel size; `None`: the scene's default.
    pub voxel_size_m: Option<f32>,
    /// RANSAC iterations (DESIGN §10: 50,000).
    pub ransac_iters: usize,
    pub seed: u64,
}

impl Default for RegisterOptions {
    fn default() -> Self {
        Self {
            method: Method::Fpfh,
            estimator: Estimator::Ransac,
            scene: None,
            voxel_size_m: None,
            ransac_iters: 50_000,
            seed: 0,
        }
    }
}

impl RegisterOptions {
    pub fn scene_for(&self, source: &PointCloud, target: &PointCloud) -> Scene {
        self.scene.unwrap_or_else(|| Scene::detect(source, target))
    }

    pub fn estimator_config(&self, scene: Scene) -> EstimatorConfig {
        let mut cfg = scene.estimator_config();
        cfg.ransac.iterations = self.ransac_iters;
        cfg.ransac.seed = self.seed;
        cfg
    }

    pub fn fpfh_config(&self, scene: Scene) -> FpfhConfig {
        FpfhConfig {
            voxel_size_m: self.voxel_size_m.unwrap_or_else(|| scene.fpfh_voxel_size_m()),
            ..FpfhConfig::default()
        }
    }
}

/// Wall time of each stage, in order.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Timings(pub Vec<(String, f64)>);

impl Timings {
    /// Runs `f`, recording its wall time under `stage`.
    pub fn time<T>(&mut self, stage: &str, f: impl FnOnce() -> T) -> T {
        let start = Instant::now();
        let out = f();
        self.0.push((stage.to_string(), start.elapsed().as_secs_f64() * 1e3));
        out
    }

    pub fn total_ms(&self) -> f64 {
        self.0.iter().map(|(_, ms)| ms).sum()
    }
}

/// What one registration produced.
#[derive(Clone, Debug)]
pub struct Registration {
    pub result: RegistrationResult,
    pub correspondences: Correspondences,
    pub scene: Scene,
    pub timings: Timings,
}

/// What the per-cloud stage produced: reusable for every pair the cloud is part of.
#[derive(Clone, Debug)]
pub enum CloudFeatures {
    Fpfh(Described),
}

/// A configured registration front end + estimator, for many pairs of one scene kind.
pub struct Registrar {
    pub opts: RegisterOptions,
    pub scene: Scene,
    fpfh: Fpfh,
    fpfh_mutual: bool,
    estimator_config: EstimatorConfig,
}

impl Registrar {
    pub fn new(opts: &RegisterOptions, scene: Scene) -> anyhow::Result<Self> {
        if opts.method == Method::Learned {
            anyhow::bail!(
                "--method learned: the learned model has not landed in this build yet; use --method fpfh"
            );
        }
        let fpfh_config = opts.fpfh_config(scene);
        let fpfh_mutual = fpfh_config.mutual;
        let fpfh = Fpfh::new(fpfh_config).context("bad FPFH configuration")?;
        Ok(Self { opts: opts.clone(), scene, fpfh, fpfh_mutual, estimator_config: opts.estimator_config(scene) })
    }

    /// Per-cloud stage (FPFH: voxel grid, normals, descriptors).
    pub fn describe(&self, cloud: &PointCloud) -> anyhow::Result<CloudFeatures> {
        let described = self.fpfh.describe(cloud).context("FPFH description failed")?;
        Ok(CloudFeatures::Fpfh(described))
    }

    /// Per-pair matching stage.
    pub fn correspond(&self, source: &CloudFeatures, target: &CloudFeatures) -> Correspondences {
        match (source, target) {
            (CloudFeatures::Fpfh(s), CloudFeatures::Fpfh(t)) => {
                d3former_fpfh::match_descriptors(s, t, self.fpfh_mutual)
            }
        }
    }

    /// Pose stage: the chosen estimator; every failure is a [`RegistrationFailed`] (exit 1).
    pub fn estimate(&self, corr: &Correspondences) -> anyhow::Result<RegistrationResult> {
        let estimator = self.opts.estimator;
        if corr.len() < 3 {
            return Err(anyhow::Error::new(RegistrationFailed(format!(
                "only {} correspondences (need at least 3)",
                corr.len()
            ))));
        }
        estimator
            .estimate(corr, &self.estimator_config)
            .map_err(|e| anyhow::Error::new(RegistrationFailed(format!("{estimator}: {e}"))))
    }
}

/// Registers `source` onto `target` in this process.
pub fn register(
    source: &PointCloud,
    target: &PointCloud,
    opts: &RegisterOptions,
) -> anyhow::Result<Registration> {
    let scene = opts.scene_for(source, target);
    let registrar = Registrar::new(opts, scene)?;
    let mut timings = Timings::default();
    let src = timings.time("describe_source", || registrar.describe(source))?;
    let tgt = timings.time("describe_target", || registrar.describe(target))?;
    let correspondences = timings.time("match", || registrar.correspond(&src, &tgt));
    let result = timings.time("pose", || registrar.estimate(&correspondences))?;
    Ok(Registration { result, correspondences, scene, timings })
}
