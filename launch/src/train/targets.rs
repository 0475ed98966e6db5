//! Ground-truth targets from geometry (GeoTransformer's `point_to_node_partition`,
//! `get_node_correspondences` and `SuperPointTargetGenerator`).
//!
//! - [`Patches`]: every dense point belongs to its nearest superpoint; a patch keeps
//!   the `k` nearest assigned points (padding index `n_dense`, masked).
//! - [`node_overlaps`]: for each superpoint pair whose patches can touch under the GT
//!   pose, the overlap `(share of target patch points with a source patch point
//!   within r + the same for the source) / 2`; pairs with overlap > 0 are returned.
//! - [`sample_fine_targets`]: at most 128 pairs with overlap > 0.1, drawn without
//!   replacement from a seeded RNG, for the fine stage.

use d3former_common::{cloud::transform_point, geometry::KdTree3, Transform};
use rand::seq::index::sample;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Point-to-superpoint partition of one cloud.
///
/// # Shapes
/// `indices: [m * k]` dense indices (padding = `num_dense`), `masks: [m * k]`,
/// `node_masks: [m]` (the superpoint has at least one point).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Patches {
    pub indices: Vec<u32>,
    pub masks: Vec<bool>,
    pub node_masks: Vec<bool>,
    pub k: usize,
    pub num_dense: usize,
}

fn d2(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    (0..3).map(|c| (a[c] - b[c]) * (a[c] - b[c])).sum()
}

impl Patches {
    /// Partitions `dense` among `nodes`, `k` points per patch at most.
    pub fn new(dense: &[[f32; 3]], nodes: &[[f32; 3]], k: usize) -> Self {
        let m = nodes.len();
        let mut buckets: Vec<Vec<(f32, u32)>> = vec![Vec::new(); m];
        if m > 0 {
            if let Ok(tree) = KdTree3::new(nodes) {
                let nearest: Vec<Option<(f32, u32)>> = dense.par_iter().map(|p| tree.nearest(p)).collect();
                for (i, hit) in nearest.into_iter().enumerate() {
                    if let Some((_, j)) = hit {
                        let j = j as usize;
                        buckets[j].push((d2(&dense[i], &nodes[j]), i as u32));
                    }
                }
            }
        }
        let pad = dense.len() as u32;
        let mut indices = vec![pad; m * k];
        let mut masks = vec![false; m * k];
        let mut node_masks = vec![false; m];
        for (j, b) in buckets.iter_mut().enumerate() {
            b.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
            node_masks[j] = !b.is_empty();
            for (slot, &(_, i)) in b.iter().take(k).enumerate() {
                indices[j * k + slot] = i;
                masks[j * k + slot] = true;
            }
        }
        Self { indices, masks, node_masks, k, num_dense: dense.len() }
    }

    pub fn num_nodes(&self) -> usize {
        self.node_masks.len()
    }

    /// Coordinates of every patch slot (padding slots get the origin), `[m * k]`.
    pub fn points(&self, dense: &[[f32; 3]]) -> Vec<[f32; 3]> {
        self.indices.iter().map(|&i| dense.get(i as usize).copied().unwrap_or([0.0; 3])).collect()
    }

    /// Slots `j * k .. (j + 1) * k` of superpoint `j`.
    pub fn slots(&self, j: usize) -> std::ops::Range<usize> {
        j * self.k..(j + 1) * self.k
    }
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
    let tp = target_patches.points(target_dense);
    let sp: Vec<[f32; 3]> = source_patches.points(source_dense).iter().map(|p| transform_point(t_target_source, p)).collect();
    let sn: Vec<[f32; 3]> = source_nodes.iter().map(|p| transform_point(t_target_source, p)).collect();
    let max_dist = |nodes: &[[f32; 3]], pts: &[[f32; 3]], patches: &Patches| -> Vec<f32> {
        (0..nodes.len())
            .map(|j| {
                patches.slots(j).filter(|&s| patches.masks[s]).map(|s| d2(&pts[s], &nodes[j]).sqrt()).fold(0.0, f32::max)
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
            if !target_patches.node_masks[i] {
                return out;
            }
            let t_slots: Vec<usize> = target_patches.slots(i).filter(|&s| target_patches.masks[s]).collect();
            for j in 0..sn.len() {
                if !source_patches.node_masks[j] || t_max[i] + s_max[j] + radius_m - d2(&target_nodes[i], &sn[j]).sqrt() <= 0.0 {
                    continue;
                }
                let s_slots: Vec<usize> = source_patches.slots(j).filter(|&s| source_patches.masks[s]).collect();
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
                let overlap = (t_count as f32 / t_slots.len() as f32 + s_count as f32 / s_slots.len() as f32) / 2.0;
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
pub fn sample_fine_targets(overlaps: &[(u32, u32, f32)], min_overlap: f32, max_pairs: usize, seed: u64) -> Vec<(u32, u32, f32)> {
    let keep: Vec<(u32, u32, f32)> = overlaps.iter().copied().filter(|o| o.2 > min_overlap).collect();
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

    #[test]
    fn partition_keeps_the_nearest_assigned_points() {
        let nodes = [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [50.0, 0.0, 0.0]];
        let dense = [[0.3, 0.0, 0.0], [9.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.0, 0.0], [4.9, 0.0, 0.0]];
        let p = Patches::new(&dense, &nodes, 2);
        // Node 0 owns dense 0, 2, 3, 4 -> nearest two: 2 (0.1) and 3 (0.2).
        assert_eq!(&p.indices[0..2], &[2, 3]);
        assert_eq!(&p.indices[2..4], &[1, 5]);
        assert_eq!(&p.masks[..], &[true, true, true, false, false, false]);
        assert_eq!(p.node_masks, vec![true, true, false]);
    }

    #[test]
    fn overlaps_by_hand() {
        // Target: one node with patch points at x = 0, 1; source: two nodes.
        let tn = [[0.5, 0.0, 0.0]];
        let td = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let sn = [[0.0, 0.0, 0.0], [20.0, 0.0, 0.0]];
        let sd = [[0.02, 0.0, 0.0], [0.5, 0.0, 0.0], [20.0, 0.0, 0.0]];
        let tp = Patches::new(&td, &tn, 4);
        let sp = Patches::new(&sd, &sn, 4);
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
        let ov: Vec<(u32, u32, f32)> = (0..300).map(|i| (i, i, if i % 3 == 0 { 0.05 } else { 0.5 })).collect();
        let a = sample_fine_targets(&ov, 0.1, 128, 7);
        assert_eq!(a.len(), 128);
        assert!(a.iter().all(|o| o.2 > 0.1));
        assert!(a.windows(2).all(|w| w[0].0 < w[1].0));
        assert_eq!(a, sample_fine_targets(&ov, 0.1, 128, 7));
        assert_ne!(a, sample_fine_targets(&ov, 0.1, 128, 8));
        assert_eq!(sample_fine_targets(&ov[..10], 0.1, 128, 7).len(), 6);
    }
}
