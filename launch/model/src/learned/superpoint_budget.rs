//! The superpoint budget: at most `max_superpoints` superpoints per cloud go on to FEDL and
//! RKDL, whose attention and matching cost grows with the square of their number.
//!
//! Rule: a cloud with more superpoints than the budget keeps a farthest-point sample of
//! them (spatially even: every part of a large scan keeps superpoints, at a coarser
//! spacing), started from a seeded index (ChaCha8 with the preset's `subsample_seed`), ties
//! to the lower index, in their original order. The kept superpoints' features are the
//! backbone's rows; their neighbour table is the backbone's with the dropped superpoints
//! removed (radius neighbours among the kept ones). The dense level is untouched: RKDL's
//! patches then group every dense point under its nearest kept superpoint. A cloud within
//! the budget passes unchanged, bit for bit.

use candle_core::Tensor;
use d3former_backbone::BackboneOutput;
use d3former_common::geometry::NeighborTable;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Ascending indices of `min(cap, n)` of `points`, by farthest-point sampling from a
/// seeded start.
///
/// # Shapes
/// `points`: `[n, 3]` -> `[min(cap, n)]`.
pub fn farthest_point_subset(points: &[[f32; 3]], cap: usize, seed: u64) -> Vec<usize> {
    let n = points.len();
    if cap >= n {
        return (0..n).collect();
    }
    if cap == 0 {
        return Vec::new();
    }
    let mut nearest = vec![f32::INFINITY; n]; // squared distance to the kept set
    let mut kept = Vec::with_capacity(cap);
    let mut next = ChaCha8Rng::seed_from_u64(seed).random_range(0..n);
    for _ in 0..cap {
        kept.push(next);
        let p = points[next];
        let mut far = (f32::NEG_INFINITY, 0usize);
        for (i, q) in points.iter().enumerate() {
            let d = (0..3).map(|k| (p[k] - q[k]) * (p[k] - q[k])).sum::<f32>();
            if d < nearest[i] {
                nearest[i] = d;
            }
            // Strict `>`: ties go to the lower index.
            if nearest[i] > far.0 {
                far = (nearest[i], i);
            }
        }
        next = far.1;
    }
    kept.sort_unstable();
    kept
}

/// The backbone output restricted to `keep` (ascending superpoint indices).
fn restrict(out: BackboneOutput, keep: &[usize]) -> candle_core::Result<BackboneOutput> {
    let n = out.superpoints.len();
    let mut new_index = vec![u32::MAX; n];
    for (new, &old) in keep.iter().enumerate() {
        new_index[old] = new as u32;
    }
    let t = &out.superpoint_neighbors;
    let m = keep.len();
    let mut indices = Vec::with_capacity(m * t.k);
    for &old in keep {
        let row: Vec<u32> = t
            .row(old)
            .iter()
            .filter(|&&j| (j as usize) < n && new_index[j as usize] != u32::MAX)
            .map(|&j| new_index[j as usize])
            .collect();
        indices.extend_from_slice(&row);
        indices.extend(std::iter::repeat_n(m as u32, t.k - row.len()));
    }
    let idx = Tensor::new(
        keep.iter().map(|&i| i as u32).collect::<Vec<u32>>(),
        out.superpoint_feats.device(),
    )?;
    Ok(BackboneOutput {
        superpoints: keep.iter().map(|&i| out.superpoints[i]).collect(),
        superpoint_feats: out.superpoint_feats.index_select(&idx, 0)?,
        superpoint_neighbors: NeighborTable {
            indices,
            num_queries: m,
            k: t.k,
            num_support: m,
        },
        ..out
    })
}

/// Applies the budget (see the module docs); `None` = no budget.
///
/// # Shapes
/// superpoints `[n_s]` -> `[min(n_s, cap)]`; everything else unchanged.
pub fn apply_superpoint_budget(
    out: BackboneOutput,
    cap: Option<usize>,
    seed: u64,
) -> candle_core::Result<BackboneOutput> {
    match cap {
        Some(cap) if out.superpoints.len() > cap => {
            let keep = farthest_point_subset(&out.superpoints, cap, seed);
            restrict(out, &keep)
        }
        _ => Ok(out),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn farthest_points_are_spread_seeded_and_deterministic() {
        // Two dense clusters far apart: any 2 of the FPS sample are one in each.
        let mut pts: Vec<[f32; 3]> = (0..50).map(|i| [i as f32 * 0.001, 0.0, 0.0]).collect();
        pts.extend((0..50).map(|i| [100.0 + i as f32 * 0.001, 0.0, 0.0]));
        let k = farthest_point_subset(&pts, 2, 7);
        assert_eq!(k.len(), 2);
        assert!(k[0] < 50 && k[1] >= 50, "{k:?}");
        assert_eq!(
            farthest_point_subset(&pts, 10, 7),
            farthest_point_subset(&pts, 10, 7)
        );
        assert_ne!(
            farthest_point_subset(&pts, 10, 7),
            farthest_point_subset(&pts, 10, 8)
        );
        // A grid: the sample covers it evenly (every 5 x 5 block keeps a point).
        let grid: Vec<[f32; 3]> = (0..400)
            .map(|i| [(i % 20) as f32, (i / 20) as f32, 0.0])
            .collect();
        let k = farthest_point_subset(&grid, 32, 1);
        for bx in 0..4 {
            for by in 0..4 {
                assert!(
                    k.iter().any(|&i| (i % 20) / 5 == bx && (i / 20) / 5 == by),
                    "block {bx},{by} empty"
                );
            }
        }
        assert_eq!(farthest_point_subset(&grid, 500, 1).len(), 400);
    }

    fn output(n: usize) -> BackboneOutput {
        let pts: Vec<[f32; 3]> = (0..n).map(|i| [i as f32, 0.0, 0.0]).collect();
        // Neighbours: self and the next point, padded with the shadow index n.
        let mut idx = Vec::new();
        for i in 0..n {
            idx.extend([i as u32, ((i + 1) % n) as u32, n as u32]);
        }
        let feats = Tensor::arange(0f32, (n * 2) as f32, &Device::Cpu)
            .unwrap()
            .reshape((n, 2))
            .unwrap();
        BackboneOutput {
            superpoints: pts.clone(),
            superpoint_feats: feats.clone(),
            dense_points: pts.clone(),
            dense_feats: feats,
            level_points: vec![pts],
            superpoint_neighbors: NeighborTable {
                indices: idx,
                num_queries: n,
                k: 3,
                num_support: n,
            },
            superpoint_level: 0,
            dense_level: 0,
        }
    }

    #[test]
    fn the_budget_is_honoured_and_consistent() {
        let out = apply_superpoint_budget(output(10), Some(4), 3).unwrap();
        assert_eq!(out.superpoints.len(), 4);
        assert_eq!(out.superpoint_feats.dims(), &[4, 2]);
        let t = &out.superpoint_neighbors;
        assert_eq!((t.num_queries, t.num_support, t.k), (4, 4, 3));
        let f = out.superpoint_feats.to_vec2::<f32>().unwrap();
        for (r, p) in out.superpoints.iter().enumerate() {
            // Features follow their superpoint (row i of the input had [2i, 2i + 1]).
            assert_eq!(f[r], vec![2.0 * p[0], 2.0 * p[0] + 1.0]);
            // Each kept point lists itself first; every entry is a kept row or the shadow.
            assert_eq!(t.row(r)[0], r as u32);
            assert!(t.row(r).iter().all(|&j| j <= 4));
        }
        assert_eq!(out.dense_points.len(), 10);
        // Within the budget (or none): unchanged.
        let same = apply_superpoint_budget(output(10), Some(10), 3).unwrap();
        assert_eq!(same.superpoints, output(10).superpoints);
        assert_eq!(
            apply_superpoint_budget(output(10), None, 3)
                .unwrap()
                .superpoint_neighbors,
            output(10).superpoint_neighbors
        );
    }
}
