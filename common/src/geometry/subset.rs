//! The seeded point limit: which `limit` of `n` points a model keeps.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `limit` of the indices `0..n`, drawn by a partial Fisher-Yates shuffle with ChaCha8
/// seeded by `seed`, returned in ascending order (the points keep their order); all of
/// them when `n <= limit`.
pub fn seeded_subset(n: usize, limit: usize, seed: u64) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..n).collect();
    if n <= limit {
        return idx;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for i in 0..limit {
        let j = rng.random_range(i..n);
        idx.swap(i, j);
    }
    idx.truncate(limit);
    idx.sort_unstable();
    idx
}

/// `points` cut to at most `limit` by [`seeded_subset`].
pub fn limit_points(points: Vec<[f32; 3]>, limit: usize, seed: u64) -> Vec<[f32; 3]> {
    if points.len() <= limit {
        return points;
    }
    seeded_subset(points.len(), limit, seed)
        .into_iter()
        .map(|i| points[i])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_subset_is_sorted_distinct_seeded_and_whole_below_the_limit() {
        let a = seeded_subset(1000, 100, 7);
        assert_eq!(a.len(), 100);
        assert!(a.windows(2).all(|w| w[0] < w[1]), "ascending and distinct");
        assert!(a.iter().all(|&i| i < 1000));
        assert_eq!(a, seeded_subset(1000, 100, 7));
        assert_ne!(a, seeded_subset(1000, 100, 8));
        assert_eq!(seeded_subset(5, 10, 1), vec![0, 1, 2, 3, 4]);
    }
}
