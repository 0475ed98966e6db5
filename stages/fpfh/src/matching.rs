//! Mutual nearest neighbours in FPFH space.

use d3former_common::Correspondences;

use crate::forest::nearest_both_ways_forest;
use crate::{histogram::FPFH_BINS, nearest::nearest_both_ways, Described, NnConfig};

/// Rows whose descriptor is not all zero (points that had neighbours) and their descriptors.
fn searchable(d: &[[f32; FPFH_BINS]]) -> (Vec<u32>, Vec<[f32; FPFH_BINS]>) {
    let rows: Vec<u32> = (0..d.len() as u32)
        .filter(|&i| d[i as usize].iter().any(|&x| x != 0.0))
        .collect();
    let desc = rows.iter().map(|&i| d[i as usize]).collect();
    (rows, desc)
}

/// [`match_descriptors_with`] with the default search ([`NnConfig::default`]: brute force up
/// to 32M descriptor pairs, the kd-forest above).
pub fn match_descriptors(src: &Described, tgt: &Described, mutual: bool) -> Correspondences {
    match_descriptors_with(src, tgt, mutual, &NnConfig::default())
}

/// Matches every source point to its nearest target point in descriptor space
/// (squared Euclidean; exact or by the kd-forest as `nn` says); with `mutual`, keeps only pairs that are each other's
/// nearest (falling back to the one-way matches when fewer than 3 are mutual, as
/// Open3D). Points whose descriptor is all zero (no neighbours) are never matched.
///
/// # Shapes
/// `src`: `[m_s]` described points, `tgt`: `[m_t]` -> correspondences `[c]`, ordered
/// by source index; weights 1, patch 0.
pub fn match_descriptors_with(
    src: &Described,
    tgt: &Described,
    mutual: bool,
    nn: &NnConfig,
) -> Correspondences {
    let (s_rows, s_desc) = searchable(&src.descriptors);
    let (t_rows, t_desc) = searchable(&tgt.descriptors);
    let (s_best, t_best) = if nn.exact_for(s_desc.len(), t_desc.len()) {
        nearest_both_ways(&s_desc, &t_desc) // [m_s'], [m_t']
    } else {
        nearest_both_ways_forest(&s_desc, &t_desc, nn.forest)
    };
    // (source row, target row) over the searchable subsets.
    let mut pairs: Vec<(usize, usize)> = s_best
        .iter()
        .enumerate()
        .filter(|(_, b)| b.1 != u32::MAX)
        .map(|(a, b)| (a, b.1 as usize))
        .collect();
    if mutual {
        let kept: Vec<(usize, usize)> = pairs
            .iter()
            .copied()
            .filter(|&(a, b)| t_best[b].1 as usize == a)
            .collect();
        if kept.len() >= 3 {
            pairs = kept;
        }
    }
    let mut c = Correspondences::default();
    for (a, b) in pairs {
        c.push(
            src.points[s_rows[a] as usize],
            tgt.points[t_rows[b] as usize],
            1.0,
            0,
        );
    }
    c
}
