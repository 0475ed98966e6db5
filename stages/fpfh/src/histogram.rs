//! SPFH and FPFH histograms over precomputed neighbourhoods.

use rayon::prelude::*;

use crate::pair::{feature_bins, pair_features};

/// Bins per angle feature.
pub const FPFH_BINS_PER_FEATURE: usize = 11;
/// Descriptor length (3 features x 11 bins).
pub const FPFH_BINS: usize = 3 * FPFH_BINS_PER_FEATURE;

/// Fixed-stride neighbour lists: row `i` holds `counts[i]` entries, sorted by
/// `(squared distance, index)`, the point itself included.
pub(crate) struct Neighbourhoods {
    /// Row stride.
    pub k: usize,
    /// `[n]`.
    pub counts: Vec<u32>,
    /// `[n * k]` point indices.
    pub index: Vec<u32>,
    /// `[n * k]` squared distances.
    pub dist2: Vec<f32>,
}

impl Neighbourhoods {
    /// The entries of row `i` within squared radius `r2`, at most `limit` of them
    /// (a prefix, since rows are sorted).
    #[inline]
    pub fn prefix(
        &self,
        i: usize,
        r2: f32,
        limit: usize,
    ) -> impl Iterator<Item = (u32, f32)> + Clone + '_ {
        let row = i * self.k..i * self.k + self.counts[i] as usize;
        self.index[row.clone()]
            .iter()
            .zip(&self.dist2[row])
            .take(limit)
            .take_while(move |&(_, &d)| d < r2)
            .map(|(&j, &d)| (j, d))
    }
}

/// Simplified point feature histograms: for every point, the 3 x 11-bin histograms of
/// the pair features to its (other) neighbours, each sub-histogram summing to 100.
///
/// # Shapes
/// `points`, `normals`: `[n, 3]` -> `[n, 33]`.
pub(crate) fn spfh(
    points: &[[f32; 3]],
    normals: &[[f32; 3]],
    nb: &Neighbourhoods,
    r2: f32,
    limit: usize,
) -> Vec<[f32; FPFH_BINS]> {
    (0..points.len())
        .into_par_iter()
        .map(|i| {
            let mut h = [0f32; FPFH_BINS];
            let others = nb.prefix(i, r2, limit).filter(|&(j, _)| j as usize != i);
            let m = others.clone().count();
            if m == 0 {
                return h;
            }
            let incr = 100.0 / m as f32;
            for (j, _) in others {
                let j = j as usize;
                let f = pair_features(&points[i], &normals[i], &points[j], &normals[j]);
                let b = feature_bins(&f);
                h[b[0]] += incr;
                h[FPFH_BINS_PER_FEATURE + b[1]] += incr;
                h[2 * FPFH_BINS_PER_FEATURE + b[2]] += incr;
            }
            h
        })
        .collect()
}

/// FPFH: the neighbours' SPFHs weighted by 1 / squared distance (Open3D), each
/// sub-histogram renormalised to 100, plus the point's own SPFH: every 11-bin block
/// of a point with neighbours sums to 200. Points without neighbours get zeros.
///
/// # Shapes
/// `spfh`: `[n, 33]` -> `[n, 33]`.
pub(crate) fn fpfh(
    spfh: &[[f32; FPFH_BINS]],
    nb: &Neighbourhoods,
    r2: f32,
    limit: usize,
) -> Vec<[f32; FPFH_BINS]> {
    (0..spfh.len())
        .into_par_iter()
        .map(|i| {
            let mut h = [0f32; FPFH_BINS];
            let mut any = false;
            for (j, d2) in nb.prefix(i, r2, limit) {
                if j as usize == i {
                    continue;
                }
                any = true;
                if d2 == 0.0 {
                    continue;
                }
                let w = 1.0 / d2;
                let s = &spfh[j as usize];
                for b in 0..FPFH_BINS {
                    h[b] += s[b] * w;
                }
            }
            if !any {
                return h;
            }
            for block in 0..3 {
                let range = block * FPFH_BINS_PER_FEATURE..(block + 1) * FPFH_BINS_PER_FEATURE;
                let sum: f32 = h[range.clone()].iter().sum();
                let scale = if sum != 0.0 { 100.0 / sum } else { 0.0 };
                for b in range {
                    h[b] = h[b] * scale + spfh[i][b];
                }
            }
            h
        })
        .collect()
}
