//! Which nearest-neighbour search the matcher runs: brute force (exact) or the kd-forest
//! (approximate, sub-quadratic), chosen by the size of the problem.

use std::str::FromStr;

use serde::{Deserialize, Serialize};

pub use crate::forest::ForestParams;

/// How feature-space nearest neighbours are found.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NnMode {
    /// Brute force up to [`NnConfig::brute_force_max_pairs`] descriptor pairs, the
    /// kd-forest above.
    #[default]
    Auto,
    /// Brute force always (exact, `O(m_s m_t)`).
    Exact,
    /// The kd-forest always.
    Approx,
}

impl NnMode {
    pub fn name(self) -> &'static str {
        match self {
            NnMode::Auto => "auto",
            NnMode::Exact => "exact",
            NnMode::Approx => "approx",
        }
    }
}

impl FromStr for NnMode {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "auto" => Ok(NnMode::Auto),
            "exact" => Ok(NnMode::Exact),
            "approx" => Ok(NnMode::Approx),
            _ => Err(format!(
                "unknown nearest-neighbour mode {s:?} (expected auto, exact or approx)"
            )),
        }
    }
}

/// Nearest-neighbour search settings of the FPFH matcher.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NnConfig {
    pub mode: NnMode,
    /// `Auto`: brute force while `m_s * m_t` is at most this. 32M: measured on the tiled
    /// real pair, brute force and the forest take about the same time at 1x (4,144 x 5,105
    /// = 21M, so that pair stays exact), the forest is faster from 2x (8,222 x 10,121) on.
    pub brute_force_max_pairs: u64,
    pub forest: ForestParams,
}

impl Default for NnConfig {
    fn default() -> Self {
        Self {
            mode: NnMode::Auto,
            brute_force_max_pairs: 32_000_000,
            forest: ForestParams::default(),
        }
    }
}

impl NnConfig {
    pub fn with_mode(mode: NnMode) -> Self {
        Self {
            mode,
            ..Self::default()
        }
    }

    /// Whether brute force runs for `m_s` x `m_t` descriptors.
    pub fn exact_for(&self, m_s: usize, m_t: usize) -> bool {
        match self.mode {
            NnMode::Exact => true,
            NnMode::Approx => false,
            NnMode::Auto => (m_s as u64) * (m_t as u64) <= self.brute_force_max_pairs,
        }
    }
}
