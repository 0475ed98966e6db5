//! In-process registration: two clouds in, `T_target_source` out.
//!
//! The same per-stage functions run here in one process and in the multi-process
//! pipeline (`launch/pipeline`), so both give the same transform bit for bit.
//!
//! Stages of the classical path (`--method fpfh`): `describe` (voxel grid, normals,
//! FPFH; once per cloud) -> `match` (mutual nearest neighbours in feature space) ->
//! `pose` (the chosen estimator).
//!
//! The learned path (`--method learned`): `backbone` (voxel grid, pyramid,
//! KPConv-FPN; once per cloud) -> `match` (FEDL transformer + RKDL matching) ->
//! `pose`; the pipeline runs `match` as two processes, [`Registrar::fedl`] and
//! [`Registrar::rkdl`]. Inference never reads the ground truth.

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;
use d3former_common::geometry::{centroid, search_rotations, transform_points, turn_about};
use d3former_common::{Correspondences, PointCloud, Transform};
use d3former_fpfh::{Described, Fpfh, FpfhConfig, NnConfig, NnMode};
use d3former_pose::{Estimator, EstimatorConfig, RegistrationResult};
use serde::{Deserialize, Serialize};

use crate::exit::RegistrationFailed;
use crate::fitness::{evaluate_clouds, Fitness};
use crate::hints;
use crate::learned::{describe_learned, fedl_stage, rkdl_on_feats, CloudModel, FedlOutput};
use crate::{Model, ModelConfig, ModelWeights};
use d3former_backbone::KpConvFpn;
use d3former_fedl::Fedl;
use d3former_rkdl::Rkdl;

/// Which correspondence front end runs before the pose estimator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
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
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Scene {
    /// Rooms seen by an RGB-D camera (3DMatch thresholds, FPFH voxel 5 cm).
    Indoor,
    /// LiDAR sweeps of streets (KITTI thresholds, FPFH voxel 30 cm).
    Outdoor,
}

impl Scene {
    pub fn name(self) -> &'static str {
        match self {
            Scene::Indoor => "indoor",
            Scene::Outdoor => "outdoor",
        }
    }
}

impl fmt::Display for Scene {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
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

    /// Correspondence distance of [`crate::fitness`] (Open3D's `max_correspondence_distance`):
    /// the scene's RANSAC inlier threshold (5 cm indoors, 30 cm outdoors), the same whichever
    /// estimator ran, so `fitness` compares across estimators.
    /// The vertical of the frames this scene kind's models were trained in: the image's
    /// `y` of the indoor camera frames (3DMatch and the synthetic fragments), `z` of LiDAR
    /// scans. The rotation search turns the source about it.
    pub fn model_up(self) -> nalgebra::Unit<nalgebra::Vector3<f64>> {
        match self {
            Scene::Indoor => nalgebra::Vector3::y_axis(),
            Scene::Outdoor => nalgebra::Vector3::z_axis(),
        }
    }

    pub fn fitness_threshold_m(self) -> f64 {
        self.estimator_config().ransac.inlier_threshold_m
    }

    pub fn estimator_config(self) -> EstimatorConfig {
        match self {
            Scene::Indoor => EstimatorConfig::indoor(),
            Scene::Outdoor => EstimatorConfig::outdoor(),
        }
    }
}

/// Everything that selects how a pair is registered (the pipeline hands it to every stage
/// process in the run spec, with the scene fixed).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RegisterOptions {
    pub method: Method,
    pub estimator: Estimator,
    /// `None`: detected from the clouds' extent.
    pub scene: Option<Scene>,
    /// FPFH voxel size; `None`: the scene's default.
    pub voxel_size_m: Option<f32>,
    /// RANSAC iterations (docs/method.md §10: 50,000).
    pub ransac_iters: usize,
    pub seed: u64,
    /// Learned path: weights (`None`: the model embedded in the binary).
    pub model: Option<PathBuf>,
    /// Learned path: preset name or config TOML (`None`: `config.toml` beside
    /// `model`, else the scene's [`default_preset`]).
    pub preset: Option<String>,
    /// Learned path: Table 1 sampling plan (250 .. 5000).
    pub samples: usize,
    /// FPFH path: feature-space nearest neighbours (brute force / kd-forest by size).
    pub fpfh_nn: NnMode,
    /// Learned path: superpoint budget per cloud; `None`: the preset's `max_superpoints`.
    pub max_superpoints: Option<usize>,
    /// Test-time rotation search: register this many turned copies of the source
    /// ([`search_rotations`]) and keep the pose with the most inliers; 1 = off.
    pub rotations: usize,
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
            model: None,
            preset: None,
            samples: 5000,
            fpfh_nn: NnMode::Auto,
            max_superpoints: None,
            rotations: 1,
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
            voxel_size_m: self
                .voxel_size_m
                .unwrap_or_else(|| scene.fpfh_voxel_size_m()),
            ..FpfhConfig::default()
        }
    }
}

fn ms_since(start: Instant) -> f64 {
    start.elapsed().as_secs_f64() * 1e3
}

/// Wall time of each stage, in order.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Timings(pub Vec<(String, f64)>);

impl Timings {
    /// Runs `f`, recording its wall time under `stage`.
    pub fn time<T>(&mut self, stage: &str, f: impl FnOnce() -> T) -> T {
        let start = Instant::now();
        let out = f();
        self.0
            .push((stage.to_string(), start.elapsed().as_secs_f64() * 1e3));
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
    /// Open3D's `fitness` / `inlier_rmse` of the result on the whole clouds.
    pub fit: Fitness,
    pub correspondences: Correspondences,
    pub scene: Scene,
    pub timings: Timings,
    /// What the rotation search did; `None` when it was off.
    pub rotation_search: Option<RotationSearch>,
}

/// The test-time rotation search of one pair (`--rotations N`, N > 1).
#[derive(Clone, Debug, Serialize)]
pub struct RotationSearch {
    /// Turned copies of the source tried, the unturned source first.
    pub copies: usize,
    /// The copy whose pose has the most inliers (the earliest on a tie; 0: unturned).
    pub best: usize,
    /// That copy's turn (degrees).
    pub best_turn_deg: f64,
    /// Inliers of each copy's pose (0 where the pose failed).
    pub inliers: Vec<usize>,
}

/// What the per-cloud stage produced: reusable for every pair the cloud is part of.
#[derive(Clone, Debug)]
pub enum CloudFeatures {
    Fpfh(Described),
    /// Backbone output + the dense level's radius neighbours (RKDL's saliency).
    Learned(Box<LearnedCloud>),
}

pub use crate::learned::LearnedCloud;

/// The preset a learned registration uses when none is named.
///
/// Indoors the rotation-invariant `indoor-small-cyl`: real scans come turned (3DMatch pairs:
/// median relative rotation 19 deg, 3DLoMatch 72 deg, 90th percentiles 48 / 151 deg), and on
/// the synthetic val split's four RRs (3DMatch-like and 3DLoMatch-like, plain and turned) it
/// scores 0.612 against `indoor-small`'s 0.303, which registers no pair turned by more than
/// about 50 deg (`models/indoor-small-cyl/MODEL_CARD.md`). Outdoors the rotation-invariant
/// `outdoor-small-cyl`: the same val recall as `outdoor-small` on upright pairs (1.000) and
/// on turned ones (1.000 vs 0.276), and every turn of the real LiDAR pair (25 vs 1 of 25;
/// `runs/outdoor-small-cyl/MODEL_CARD.md`).
pub fn default_preset(scene: Scene) -> &'static str {
    match scene {
        Scene::Indoor => "indoor-small-cyl",
        Scene::Outdoor => "outdoor-small-cyl",
    }
}

/// Loads the learned model of `opts` for `scene` (see [`RegisterOptions::model`]).
pub fn load_model(opts: &RegisterOptions, scene: Scene) -> anyhow::Result<Model> {
    Ok(load_weights(opts, scene)?.model()?)
}

/// [`load_model`]'s configuration and checked tensors, before any stage is built.
pub fn load_weights(opts: &RegisterOptions, scene: Scene) -> anyhow::Result<ModelWeights> {
    let beside = opts
        .model
        .as_ref()
        .and_then(|m| m.parent())
        .map(|d| d.join("config.toml"))
        .filter(|p| p.is_file());
    let cfg = match (&opts.preset, beside) {
        (Some(p), _) => ModelConfig::load(p)?,
        (None, Some(c)) => ModelConfig::load(&c.to_string_lossy())?,
        (None, None) => ModelConfig::load(default_preset(scene))?,
    };
    match &opts.model {
        Some(path) => ModelWeights::read(&cfg, path)
            .with_context(|| format!("loading the model {}", path.display())),
        None => crate::embedded_weights(&cfg.name).with_context(|| {
            format!(
                "no model embedded for preset {}: pass --model FILE.safetensors",
                cfg.name
            )
        }),
    }
}

/// A configured registration front end + estimator, for many pairs of one scene kind.
pub struct Registrar {
    pub opts: RegisterOptions,
    pub scene: Scene,
    fpfh: Fpfh,
    fpfh_mutual: bool,
    fpfh_nn: NnConfig,
    pose: PoseEstimator,
    model: Option<Arc<Model>>,
}

/// The pose step alone (what the pipeline's `pose` process holds): the chosen estimator and
/// its configuration for a scene; no front end, no model.
pub struct PoseEstimator {
    method: Method,
    scene: Scene,
    estimator: Estimator,
    config: EstimatorConfig,
    /// FPFH's voxel size, for the hint of a failure with too few correspondences.
    fpfh_voxel_m: f32,
}

impl PoseEstimator {
    pub fn new(opts: &RegisterOptions, scene: Scene) -> Self {
        Self {
            method: opts.method,
            scene,
            estimator: opts.estimator,
            config: opts.estimator_config(scene),
            fpfh_voxel_m: opts.fpfh_config(scene).voxel_size_m,
        }
    }

    /// The chosen estimator; every failure is a [`RegistrationFailed`] (exit 1) whose
    /// message says what to change ([`crate::hints`]).
    pub fn estimate(&self, corr: &Correspondences) -> anyhow::Result<RegistrationResult> {
        if corr.len() < 3 {
            let msg = hints::too_few_correspondences(
                corr.len(),
                self.method,
                self.scene,
                self.fpfh_voxel_m,
            );
            return Err(anyhow::Error::new(RegistrationFailed(msg)));
        }
        let _span = d3former_common::profile::span("pose");
        self.estimator.estimate(corr, &self.config).map_err(|e| {
            anyhow::Error::new(RegistrationFailed(hints::pose_failure(
                self.estimator.name(),
                &e,
                corr.len(),
            )))
        })
    }
}

impl Registrar {
    pub fn new(opts: &RegisterOptions, scene: Scene) -> anyhow::Result<Self> {
        anyhow::ensure!(
            opts.max_superpoints != Some(0),
            "--max-superpoints must be at least 1"
        );
        anyhow::ensure!(opts.rotations >= 1, "--rotations must be at least 1");
        let model = match opts.method {
            Method::Learned => Some(Arc::new(load_model(opts, scene)?)),
            Method::Fpfh => None,
        };
        let fpfh_config = opts.fpfh_config(scene);
        let fpfh_mutual = fpfh_config.mutual;
        let fpfh = Fpfh::new(fpfh_config).context("bad FPFH configuration")?;
        let fpfh_nn = NnConfig::with_mode(opts.fpfh_nn);
        Ok(Self {
            opts: opts.clone(),
            scene,
            fpfh,
            fpfh_mutual,
            fpfh_nn,
            pose: PoseEstimator::new(opts, scene),
            model,
        })
    }

    /// The learned model, when the method is `learned`.
    pub fn model(&self) -> Option<&Model> {
        self.model.as_deref()
    }

    /// Per-cloud stage (FPFH: voxel grid, normals, descriptors; learned: voxel
    /// grid, pyramid, backbone).
    pub fn describe(&self, cloud: &PointCloud) -> anyhow::Result<CloudFeatures> {
        match &self.model {
            None => Ok(CloudFeatures::Fpfh(
                self.fpfh
                    .describe(cloud)
                    .context("FPFH description failed")?,
            )),
            Some(model) => Ok(CloudFeatures::Learned(Box::new(
                model.prepare(cloud, self.opts.max_superpoints)?,
            ))),
        }
    }

    /// Per-pair matching stage (learned: FEDL + RKDL).
    pub fn correspond(
        &self,
        source: &CloudFeatures,
        target: &CloudFeatures,
    ) -> anyhow::Result<Correspondences> {
        match (source, target, &self.model) {
            (CloudFeatures::Fpfh(s), CloudFeatures::Fpfh(t), _) => Ok(
                d3former_fpfh::match_descriptors_with(s, t, self.fpfh_mutual, &self.fpfh_nn),
            ),
            (CloudFeatures::Learned(s), CloudFeatures::Learned(t), Some(_)) => {
                Ok(self.match_learned(s, t)?.correspondences)
            }
            _ => anyhow::bail!("the two clouds were described by different methods"),
        }
    }

    /// Learned path, per pair: FEDL then RKDL, with everything RKDL produced (superpoint
    /// matches, their patches, dense saliency: what `eval`'s PIR and repeatability read).
    pub fn match_learned(
        &self,
        source: &LearnedCloud,
        target: &LearnedCloud,
    ) -> anyhow::Result<d3former_rkdl::RkdlOutput> {
        self.learned_model()?
            .infer(source, target, self.opts.samples)
    }

    fn learned_model(&self) -> anyhow::Result<&Model> {
        self.model
            .as_deref()
            .context("the FEDL / RKDL stages need --method learned")
    }

    /// Learned path, per pair: saliency segmentation + the FEDL transformer on both clouds'
    /// superpoint outputs (the first half of [`Registrar::correspond`]).
    pub fn fedl(&self, source: &LearnedCloud, target: &LearnedCloud) -> anyhow::Result<FedlOutput> {
        fedl_stage(
            &self.learned_model()?.fedl,
            &source.backbone,
            &target.backbone,
        )
        .context("FEDL failed")
    }

    /// Learned path, per pair: RKDL on FEDL's superpoint features `[n_s, c]` / `[n_t, c]` and
    /// both clouds' dense backbone outputs (the second half of [`Registrar::correspond`]).
    pub fn rkdl(
        &self,
        src_feats: &candle_core::Tensor,
        tgt_feats: &candle_core::Tensor,
        source: &LearnedCloud,
        target: &LearnedCloud,
    ) -> anyhow::Result<d3former_rkdl::RkdlOutput> {
        rkdl_on_feats(
            &self.learned_model()?.rkdl,
            (src_feats, tgt_feats),
            (&source.backbone, &source.dense_neighbors),
            (&target.backbone, &target.dense_neighbors),
            self.opts.samples,
        )
        .context("RKDL matching failed")
    }

    /// Pose stage: [`PoseEstimator::estimate`].
    pub fn estimate(&self, corr: &Correspondences) -> anyhow::Result<RegistrationResult> {
        self.pose.estimate(corr)
    }
}

/// The pipeline's `backbone` process: the model's configuration and the backbone's weights
/// only, [`Registrar::describe`]'s computation for the learned method.
pub struct BackboneStage {
    cfg: ModelConfig,
    backbone: KpConvFpn,
    max_superpoints: Option<usize>,
}

impl BackboneStage {
    /// The backbone of the model `opts` chooses for `scene`, with its superpoint budget.
    pub fn load(opts: &RegisterOptions, scene: Scene) -> anyhow::Result<Self> {
        let weights = load_weights(opts, scene)?;
        Ok(Self {
            cfg: weights.cfg.clone(),
            backbone: weights.backbone()?,
            max_superpoints: opts.max_superpoints,
        })
    }

    pub fn describe(&self, cloud: &PointCloud) -> anyhow::Result<CloudFeatures> {
        let described = describe_learned(self, cloud, self.max_superpoints)?;
        Ok(CloudFeatures::Learned(Box::new(described)))
    }
}

impl CloudModel for BackboneStage {
    fn config(&self) -> &ModelConfig {
        &self.cfg
    }
    fn backbone(&self) -> &KpConvFpn {
        &self.backbone
    }
}

/// The pipeline's `fedl` process: FEDL's weights only, [`Registrar::fedl`]'s computation.
pub struct FedlStage(Fedl);

impl FedlStage {
    /// FEDL of the model `opts` chooses for `scene` (the other stages' tensors are checked
    /// with the file, then dropped).
    pub fn load(opts: &RegisterOptions, scene: Scene) -> anyhow::Result<Self> {
        Ok(Self(load_weights(opts, scene)?.fedl()?))
    }

    pub fn run(&self, source: &LearnedCloud, target: &LearnedCloud) -> anyhow::Result<FedlOutput> {
        fedl_stage(&self.0, &source.backbone, &target.backbone).context("FEDL failed")
    }
}

/// The pipeline's `rkdl` process: RKDL's weights only, [`Registrar::rkdl`]'s computation.
pub struct RkdlStage {
    rkdl: Rkdl,
    samples: usize,
}

impl RkdlStage {
    /// RKDL of the model `opts` chooses for `scene`, with its sampling plan `opts.samples`.
    pub fn load(opts: &RegisterOptions, scene: Scene) -> anyhow::Result<Self> {
        Ok(Self {
            rkdl: load_weights(opts, scene)?.rkdl()?,
            samples: opts.samples,
        })
    }

    /// See [`Registrar::rkdl`].
    pub fn run(
        &self,
        (src_feats, tgt_feats): (&candle_core::Tensor, &candle_core::Tensor),
        source: &LearnedCloud,
        target: &LearnedCloud,
    ) -> anyhow::Result<d3former_rkdl::RkdlOutput> {
        rkdl_on_feats(
            &self.rkdl,
            (src_feats, tgt_feats),
            (&source.backbone, &source.dense_neighbors),
            (&target.backbone, &target.dense_neighbors),
            self.samples,
        )
        .context("RKDL matching failed")
    }
}

/// A seeded random subset of `n` correspondences (order kept); all when there are fewer.
/// FPFH's `--samples N`: the same draw as `eval --samples` makes for one pair.
pub fn subsample(corr: Correspondences, n: usize, seed: u64) -> Correspondences {
    use rand::SeedableRng;
    if corr.len() <= n {
        return corr;
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut keep = rand::seq::index::sample(&mut rng, corr.len(), n).into_vec();
    keep.sort_unstable();
    let mut out = Correspondences::default();
    for i in keep {
        out.push(corr.src[i], corr.tgt[i], corr.weights[i], corr.patch[i]);
    }
    out
}

impl Registrar {
    /// One pair, every stage in this process. `fpfh_samples`: FPFH only, keep a seeded
    /// random subset of this many correspondences ([`subsample`] with the run's seed; the
    /// learned path samples inside RKDL by `opts.samples` instead).
    pub fn register(
        &self,
        source: &PointCloud,
        target: &PointCloud,
        fpfh_samples: Option<usize>,
    ) -> anyhow::Result<Registration> {
        let scene = self.scene;
        let mut timings = Timings::default();
        let per_cloud = if self.model().is_some() {
            "backbone"
        } else {
            "describe"
        };
        let turns = search_rotations(self.opts.rotations, &scene.model_up());
        let search = turns.len() > 1;
        let mut unturned =
            Some(timings.time(&format!("{per_cloud}_source"), || self.describe(source))?);
        let tgt = timings.time(&format!("{per_cloud}_target"), || self.describe(target))?;
        let (mut describe_ms, mut match_ms, mut pose_ms) = (0.0, 0.0, 0.0);
        let clock = |ms: &mut f64, start: Instant| *ms += ms_since(start);
        let center = centroid(&source.points);
        let mut inliers = Vec::with_capacity(turns.len());
        // (copy, turn, result, correspondences in the turned frame); the first error kept.
        let mut best: Option<(usize, Transform, RegistrationResult, Correspondences)> = None;
        let mut first_err = None;
        for (k, q) in turns.iter().enumerate() {
            let turn = turn_about(q, &center);
            // Copy 0 is the unturned source, described above; every other copy is turned
            // and described here.
            let src = match unturned.take() {
                Some(src) => src,
                None => {
                    let mut turned = source.clone();
                    transform_points(&turn, &mut turned.points);
                    let t0 = Instant::now();
                    let src = self.describe(&turned)?;
                    clock(&mut describe_ms, t0);
                    src
                }
            };
            let t0 = Instant::now();
            let mut corr = self.correspond(&src, &tgt)?;
            if let (Some(n), Method::Fpfh) = (fpfh_samples, self.opts.method) {
                corr = subsample(corr, n, self.opts.seed);
            }
            clock(&mut match_ms, t0);
            let t0 = Instant::now();
            let pose = self.estimate(&corr);
            clock(&mut pose_ms, t0);
            match pose {
                Ok(result) => {
                    inliers.push(result.num_inliers);
                    if best
                        .as_ref()
                        .is_none_or(|b| result.num_inliers > b.2.num_inliers)
                    {
                        best = Some((k, turn, result, corr));
                    }
                }
                Err(e) => {
                    inliers.push(0);
                    first_err.get_or_insert((e, corr.len()));
                }
            }
        }
        if search {
            // Every copy after the first re-describes the source.
            timings
                .0
                .push(("search_describe_source".into(), describe_ms));
        }
        timings.0.push(("match".into(), match_ms));
        timings.0.push(("pose".into(), pose_ms));
        let Some((copy, turn, mut result, mut correspondences)) = best else {
            let (e, n) = first_err.expect("at least one copy");
            // Where the clouds are at hand, a "too few" failure also says how big they are.
            if n < 3 {
                if let Some(RegistrationFailed(msg)) = e.downcast_ref::<RegistrationFailed>() {
                    let msg = format!("{msg}{}", hints::extents_note(source, target));
                    return Err(anyhow::Error::new(RegistrationFailed(msg)));
                }
            }
            return Err(e);
        };
        if copy > 0 {
            // Back to the unturned source: T_target_source = T_target_turned * turn.
            result.t_target_source *= turn;
            let back = turn.try_inverse().expect("a rigid motion");
            transform_points(&back, &mut correspondences.src);
        }
        let rotation_search = search.then(|| RotationSearch {
            copies: turns.len(),
            best: copy,
            best_turn_deg: turns[copy].angle().to_degrees(),
            inliers,
        });
        let fit = timings.time("fitness", || {
            evaluate_clouds(
                source,
                target,
                &result.t_target_source,
                scene.fitness_threshold_m(),
            )
        })?;
        Ok(Registration {
            result,
            fit,
            correspondences,
            scene,
            timings,
            rotation_search,
        })
    }
}
