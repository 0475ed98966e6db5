//! Nearest neighbours in FPFH space (kd-tree over the 33-d descriptors).

use d3former_common::Correspondences;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use crate::{histogram::FPFH_BINS, Described};

type Desc = [f32; FPFH_BINS];

/// Descriptors that are not all zero (points that had neighbours), with their indices.
struct Searchable {
    tree: Option<ImmutableKdTree<f32, FPFH_BINS>>,
    /// tree item -> row of the described cloud.
    rows: Vec<u32>,
}

impl Searchable {
    fn new(d: &[Desc]) -> Self {
        let rows: Vec<u32> = (0..d.len() as u32).filter(|&i| d[i as usize].iter().any(|&x| x != 0.0)).collect();
        let pts: Vec<Desc> = rows.iter().map(|&i| d[i as usize]).collect();
        let tree = if pts.is_empty() { None } else { ImmutableKdTree::new_from_slice(&pts).ok() };
        Self { tree, rows }
    }

    /// For every searchable row of `queries`, its nearest row here: `[len(queries)]`,
    /// `u32::MAX` where there is none.
    fn nearest_all(&self, queries: &[Desc], query_rows: &[u32]) -> Vec<u32> {
        let mut out = vec![u32::MAX; queries.len()];
        let Some(tree) = &self.tree else { return out };
        let found: Vec<u32> = query_rows
            .par_iter()
            .map(|&q| {
                let it = tree.query(&queries[q as usize]).nearest_one::<SquaredEuclidean<f32>>().execute();
                self.rows[it.item as usize]
            })
            .collect();
        for (&q, f) in query_rows.iter().zip(found) {
            out[q as usize] = f;
        }
        out
    }
}

/// Matches every source point to its nearest target point in descriptor space
/// (squared Euclidean); with `mutual`, keeps only pairs that are each other's nearest
/// (falling back to the one-way matches when fewer than 3 are mutual, as Open3D).
/// Points whose descriptor is all zero (no neighbours) are never matched.
///
/// # Shapes
/// `src`: `[m_s]` described points, `tgt`: `[m_t]` -> correspondences `[c]`, ordered
/// by source index; weights 1, patch 0.
pub fn match_descriptors(src: &Described, tgt: &Described, mutual: bool) -> Correspondences {
    let s = Searchable::new(&src.descriptors);
    let t = Searchable::new(&tgt.descriptors);
    let s_to_t = t.nearest_all(&src.descriptors, &s.rows); // [m_s]
    let mut pairs: Vec<(u32, u32)> =
        s.rows.iter().filter_map(|&i| Some((i, *s_to_t.get(i as usize).filter(|&&j| j != u32::MAX)?))).collect();
    if mutual {
        let t_to_s = s.nearest_all(&tgt.descriptors, &t.rows); // [m_t]
        let kept: Vec<(u32, u32)> = pairs.iter().copied().filter(|&(i, j)| t_to_s[j as usize] == i).collect();
        if kept.len() >= 3 {
            pairs = kept;
        }
    }
    let mut c = Correspondences::default();
    for (i, j) in pairs {
        c.push(src.points[i as usize], tgt.points[j as usize], 1.0, 0);
    }
    c
}
