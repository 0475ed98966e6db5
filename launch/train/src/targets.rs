//! Ground-truth targets from geometry (GeoTransformer's `point_to_node_partition`,
//! `get_node_correspondences` and `SuperPointTargetGenerator`).
//!
//! - patches: RKDL's [`Patches`] (`d3former_rkdl::point_to_node_partition`), the same
//!   partition inference uses;
//! - [`node_overlaps`]: for each superpoint pair whose patches can touch under the GT
//!   pose, the overlap `(share of target patch points with a source patch point
//!   within r + the same for the source) / 2`; pairs with overlap > 0 are returned.
//! - [`sample_fine_targets`]: at most 128 pairs with overlap > 0.1, drawn without
//!   replacement from a seeded RNG, for the fine stage.

use d3former_common::{cloud::transform_point, Transform};
use d3former_rkdl::Patches;
use rand::seq::index::sample;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

fn d2(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    (0..3).map(|c| (a[c] - b[c]) * (a[c] - b[c])).sum()
}

/// Coordinates of every patch slot (padding slots get the origin), `[m * k]`.
pub fn patch_points(patches: &Patches, dense: &[[f32; 3]]) -> Vec<[f32; 3]> {
    patches
        .knn
        .iter()
        .map(|&i| dense.get(i as usize).copied().unwrap_or([0.0; 3]))
        .collect()
}

fn slots(p: &Patches, j: usize) -> std::ops::Range<usize> {
    j * p.k..(j + 1) * p.k
}

/// Superpoint pairs with patch overlap > 0 as `(target, source, overlap)`, in
/// row-major order, under `t_target_source` with matching radius `radius_m`.
pub fn node_overlaps(
    target_nodes: &[[f32; 3]],
    target_dense: &[[f32; 3]],
    target_patches: &Patches,
    source_nodes: &[[f32; 3]],
    source_dense: &[[f32; 3]],
    source_patches: &Patches,
    t_target_source: &Transform,
    radius_m: f32,
) -> Vec<(u32, u32, f32)> {
    let tp = patch_points(target_patches, target_dense);
    let sp: Vec<[f32; 3]> = patch_points(source_patches, source_dense)
        .iter()
        .map(|p| transform_point(t_target_source, p))
        .collect();
    let sn: Vec<[f32; 3]> = source_nodes
        .iter()
        .map(|p| transform_point(t_target_source, p))
        .collect();
    let max_dist = |nodes: &[[f32; 3]], pts: &[[f32; 3]], patches: &Patches| -> Vec<f32> {
        (0..nodes.len())
            .map(|j| {
                slots(patches, j)
                    .filter(|&s| patches.knn_mask[s])
                    .map(|s| d2(&pts[s], &nodes[j]).sqrt())
                    .fold(0.0, f32::max)
            })
            .collect()
    };
    let t_max = max_dist(target_nodes, &tp, target_patches);
    let s_max = max_dist(&sn, &sp, source_patches);
    let r2 = radius_m * radius_m;
    let rows: Vec<Vec<(u32, u32, f32)>> = (0..target_nodes.len())
        .into_par_iter()
        .map(|i| {
            let mut out = Vec::new();
            if !target_patches.node_mask[i] {
                return out;
            }
            let t_slots: Vec<usize> = slots(target_patches, i)
                .filter(|&s| target_patches.knn_mask[s])
                .collect();
            for j in 0..sn.len() {
                if !source_patches.node_mask[j]
                    || t_max[i] + s_max[j] + radius_m - d2(&target_nodes[i], &sn[j]).sqrt() <= 0.0
                {
                    continue;
                }
                let s_slots: Vec<usize> = slots(source_patches, j)
                    .filter(|&s| source_patches.knn_mask[s])
                    .collect();
                let mut s_hit = vec![false; s_slots.len()];
                let mut t_count = 0usize;
                for &a in &t_slots {
                    let mut hit = false;
                    for (bi, &b) in s_slots.iter().enumerate() {
                        if d2(&tp[a], &sp[b]) < r2 {
                            hit = true;
                            s_hit[bi] = true;
                        }
                    }
                    t_count += hit as usize;
                }
                let s_count = s_hit.iter().filter(|&&h| h).count();
                let overlap = (t_count as f32 / t_slots.len() as f32
                    + s_count as f32 / s_slots.len() as f32)
                    / 2.0;
                if overlap > 0.0 {
                    out.push((i as u32, j as u32, overlap));
                }
            }
            out
        })
        .collect();
    rows.into_iter().flatten().collect()
}

/// At most `max_pairs` of the pairs with overlap > `min_overlap`, chosen without
/// replacement by a ChaCha8 RNG seeded with `seed`; returned in input order.
pub fn sample_fine_targets(
    overlaps: &[(u32, u32, f32)],
    min_overlap: f32,
    max_pairs: usize,
    seed: u64,
) -> Vec<(u32, u32, f32)> {
    let keep: Vec<(u32, u32, f32)> = overlaps
        .iter()
        .copied()
        .filter(|o| o.2 > min_overlap)
        .collect();
    if keep.len() <= max_pairs {
        return keep;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut chosen = sample(&mut rng, keep.len(), max_pairs).into_vec();
    chosen.sort_unstable();
    chosen.into_iter().map(|i| keep[i]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use d3former_rkdl::point_to_node_partition;

    #[test]
    fn overlaps_by_hand() {
        // Target: one node with patch points at x = 0, 1; source: two nodes.
        let tn = [[0.5, 0.0, 0.0]];
        let td = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let sn = [[0.0, 0.0, 0.0], [20.0, 0.0, 0.0]];
        let sd = [[0.02, 0.0, 0.0], [0.5, 0.0, 0.0], [20.0, 0.0, 0.0]];
        let tp = point_to_node_partition(&tn, &td, 4).unwrap();
        let sp = point_to_node_partition(&sn, &sd, 4).unwrap();
        let ov = node_overlaps(&tn, &td, &tp, &sn, &sd, &sp, &Transform::identity(), 0.05);
        // Target: 1 of 2 points hit; source node 0: 1 of 2 hit -> 0.5. Node 1 too far.
        assert_eq!(ov, vec![(0, 0, 0.5)]);
        // Under a 19.98 m shift the other source node lands on target x = 0 ... 0.02 away.
        let mut t = Transform::identity();
        t[(0, 3)] = -19.98;
        let ov = node_overlaps(&tn, &td, &tp, &sn, &sd, &sp, &t, 0.05);
        assert_eq!(ov, vec![(0, 1, 0.75)]);
    }

    #[test]
    fn sampling_is_seeded_and_bounded() {
        let ov: Vec<(u32, u32, f32)> = (0..300)
            .map(|i| (i, i, if i % 3 == 0 { 0.05 } else { 0.5 }))
            .collect();
        let a = sample_fine_targets(&ov, 0.1, 128, 7);
        assert_eq!(a.len(), 128);
        assert!(a.iter().all(|o| o.2 > 0.1));
        assert!(a.windows(2).all(|w| w[0].0 < w[1].0));
        assert_eq!(a, sample_fine_targets(&ov, 0.1, 128, 7));
        assert_ne!(a, sample_fine_targets(&ov, 0.1, 128, 8));
        assert_eq!(sample_fine_targets(&ov[..10], 0.1, 128, 7).len(), 6);
    }
}
