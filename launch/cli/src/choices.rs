//! Closed sets of command-line values as `clap::ValueEnum`s, so that a wrong value is
//! refused while parsing, with the valid ones listed (`--estimator icp` -> "possible
//! values: svd, lgr, ransac"). [`d3former_model::Method`] and
//! [`d3former_model::Scene`] are value enums themselves.

use d3former_fpfh::NnMode;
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
    /// else indoor-small / outdoor-small by scene).
    #[arg(long)]
    pub preset: Option<String>,
}
