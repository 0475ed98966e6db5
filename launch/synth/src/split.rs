//! Scene (or sequence) splits: a seeded shuffle, then test, val, train.

use crate::seed::{derive, Stream};
use serde::{Deserialize, Serialize};

/// Which part of the dataset a scene belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Split {
    Train,
    Val,
    Test,
}

/// Split fractions (val 0.1, test 0.15 of the scenes).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SplitConfig {
    pub val_fraction: f32,
    pub test_fraction: f32,
}

impl Default for SplitConfig {
    fn default() -> Self {
        Self {
            val_fraction: 0.1,
            test_fraction: 0.15,
        }
    }
}

/// The split of each of `n` items. With `n >= 3` each split gets at least one.
pub fn assign(seed: u64, n: usize, cfg: &SplitConfig) -> Vec<Split> {
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&i| (derive(seed, Stream::Split, &[i as u64]), i));
    let at_least = |f: f32| {
        if n >= 3 {
            ((n as f32 * f).round() as usize).max(1)
        } else {
            0
        }
    };
    let n_test = at_least(cfg.test_fraction);
    let n_val = at_least(cfg.val_fraction).min(n.saturating_sub(n_test + 1));
    let mut out = vec![Split::Train; n];
    for (rank, &i) in order.iter().enumerate() {
        out[i] = if rank < n_test {
            Split::Test
        } else if rank < n_test + n_val {
            Split::Val
        } else {
            Split::Train
        };
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_sizes() {
        let s = assign(1, 20, &SplitConfig::default());
        assert_eq!(s.iter().filter(|x| **x == Split::Test).count(), 3);
        assert_eq!(s.iter().filter(|x| **x == Split::Val).count(), 2);
        let s3 = assign(1, 3, &SplitConfig::default());
        for k in [Split::Train, Split::Val, Split::Test] {
            assert_eq!(s3.iter().filter(|x| **x == k).count(), 1);
        }
        assert_eq!(assign(1, 1, &SplitConfig::default()), vec![Split::Train]);
        assert_eq!(
            assign(9, 20, &SplitConfig::default()),
            assign(9, 20, &SplitConfig::default())
        );
    }
}
