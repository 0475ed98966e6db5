//! Closed sets of command-line values as `clap::ValueEnum`s, so that a wrong value is
//! refused while parsing, with the valid ones listed (`--estimator icp` -> "possible
//! values: svd, lgr, ransac"). [`d3former_model::Method`] and
//! [`d3former_model::Scene`] are value enums themselves.

use d3former_fpfh::NnMode;
use d3former_model::RegisterOptions;
use d3former_pose::Estimator;

/// The pose estimator (the `d3former-pose` crate's [`Estimator`], which knows no clap).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum EstimatorArg {
    /// One weighted SVD over all correspondences.
    Svd,
    /// Local-to-global registration over superpoint-match patches.
    Lgr,
    /// RANSAC with edge-length checks.
    Ransac,
}

impl From<EstimatorArg> for Estimator {
    fn from(e: EstimatorArg) -> Self {
        match e {
            EstimatorArg::Svd => Estimator::Svd,
            EstimatorArg::Lgr => Estimator::Lgr,
            EstimatorArg::Ransac => Estimator::Ransac,
        }
    }
}

/// FPFH's feature-space nearest neighbours (the `d3former-fpfh` crate's [`NnMode`]).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum FpfhNnArg {
    /// Brute force up to 32M descriptor pairs, the kd-forest above.
    Auto,
    /// Brute force always.
    Exact,
    /// The kd-forest always.
    Approx,
}

impl From<FpfhNnArg> for NnMode {
    fn from(n: FpfhNnArg) -> Self {
        match n {
            FpfhNnArg::Auto => NnMode::Auto,
            FpfhNnArg::Exact => NnMode::Exact,
            FpfhNnArg::Approx => NnMode::Approx,
        }
    }
}

impl FpfhNnArg {
    pub fn name(self) -> &'static str {
        NnMode::from(self).name()
    }
}

/// The benchmark layout `eval` reads.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Benchmark {
    /// 3DMatch (fragment pairs with overlap > 30%).
    #[value(name = "3dmatch")]
    ThreeDMatch,
    /// 3DLoMatch (overlap 10-30%).
    #[value(name = "3dlomatch")]
    ThreeDLoMatch,
    /// KITTI odometry (LiDAR sweeps at most 10 m apart).
    Kitti,
}

impl Benchmark {
    pub fn name(self) -> &'static str {
        match self {
            Benchmark::ThreeDMatch => "3dmatch",
            Benchmark::ThreeDLoMatch => "3dlomatch",
            Benchmark::Kitti => "kitti",
        }
    }
}

impl std::fmt::Display for Benchmark {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl serde::Serialize for Benchmark {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::ValueEnum;

    #[test]
    fn names_round_trip_through_clap() {
        for b in Benchmark::value_variants() {
            assert_eq!(Benchmark::from_str(b.name(), false).unwrap(), *b);
        }
        for e in EstimatorArg::value_variants() {
            let est: Estimator = (*e).into();
            assert_eq!(EstimatorArg::from_str(est.name(), false).unwrap(), *e);
        }
    }
}

/// Which learned model a command runs: weights and preset (flattened into every command
/// that has a learned path and resolves the model as `register` does).
#[derive(clap::Args, Clone, Debug, Default)]
pub struct LearnedModelArgs {
    /// Learned method: weights (.safetensors); default: the model embedded in the binary.
    #[arg(long)]
    pub model: Option<std::path::PathBuf>,
    /// Learned method: preset name or config TOML (default: config.toml beside --model,
    /// else the scene's default: indoor-small-cyl indoors, outdoor-small-cyl outdoors).
    #[arg(long)]
    pub preset: Option<String>,
}

impl LearnedModelArgs {
    /// The default registration options with this model and preset, for a command to
    /// complete as `RegisterOptions { method, .., ..learned.options() }`.
    pub fn options(&self) -> RegisterOptions {
        RegisterOptions {
            model: self.model.clone(),
            preset: self.preset.clone(),
            ..RegisterOptions::default()
        }
    }
}

/// The learned model and both front ends' knobs (flattened into the commands that let the
/// user tune either path: `register`, `eval`, `bench scale`), so that the flags read and
/// mean the same in each.
#[derive(clap::Args, Clone, Debug)]
pub struct FrontEndArgs {
    #[command(flatten)]
    pub learned: LearnedModelArgs,
    /// Learned: at most this many superpoints per cloud go to FEDL / RKDL (spatially even,
    /// seeded selection); default: the preset's `max_superpoints`.
    #[arg(long)]
    pub max_superpoints: Option<usize>,
    /// FPFH: feature-space nearest neighbours: auto (brute force up to 32M descriptor pairs,
    /// the kd-forest above), exact (brute force) or approx (the kd-forest).
    #[arg(long, value_enum, default_value_t = FpfhNnArg::Auto)]
    pub fpfh_nn: FpfhNnArg,
}

impl FrontEndArgs {
    /// [`LearnedModelArgs::options`] with the superpoint budget and FPFH's neighbour search
    /// set as well.
    pub fn options(&self) -> RegisterOptions {
        RegisterOptions {
            max_superpoints: self.max_superpoints,
            fpfh_nn: self.fpfh_nn.into(),
            ..self.learned.options()
        }
    }
}

/// RANSAC's budget and seed, flattened into `register`, `bench rotation` and `bench scale`
/// (`eval` keeps its own pair: its help names the other draws its seed makes).
#[derive(clap::Args, Clone, Debug)]
pub struct RansacArgs {
    /// RANSAC iterations.
    #[arg(long, default_value_t = 50_000)]
    pub ransac_iters: usize,
    /// Seed of every random choice (RANSAC sampling).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

impl RansacArgs {
    /// `--ransac-iters`, refused at 0 before any work (no hypothesis could ever be drawn).
    pub fn iters(&self) -> anyhow::Result<usize> {
        anyhow::ensure!(self.ransac_iters > 0, "--ransac-iters must be at least 1");
        Ok(self.ransac_iters)
    }
}
