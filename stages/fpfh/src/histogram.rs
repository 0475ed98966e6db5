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
/// Every increment of a point's histogram is the same `100 / m`, so a bin's value depends
/// only on how many pairs fall in it, not on their order: the eight-lane path (x86 with
/// AVX2, [`crate::pair::x86::bins8`]) gives the scalar path's bits.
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
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        return spfh_with(points, normals, nb, r2, limit, |i, others, h, incr| {
            // SAFETY: the CPU has AVX2 (checked just above).
            unsafe { add_pairs_x86(points, normals, i, others, h, incr) }
        });
    }
    spfh_scalar(points, normals, nb, r2, limit)
}

/// [`spfh`] one pair at a time (the reference, and the path without AVX2).
pub(crate) fn spfh_scalar(
    points: &[[f32; 3]],
    normals: &[[f32; 3]],
    nb: &Neighbourhoods,
    r2: f32,
    limit: usize,
) -> Vec<[f32; FPFH_BINS]> {
    spfh_with(points, normals, nb, r2, limit, |i, others, h, incr| {
        for &j in others {
            let j = j as usize;
            let f = pair_features(&points[i], &normals[i], &points[j], &normals[j]);
            add_bins(h, feature_bins(&f), incr);
        }
    })
}

#[inline]
fn add_bins(h: &mut [f32; FPFH_BINS], b: [usize; 3], incr: f32) {
    h[b[0]] += incr;
    h[FPFH_BINS_PER_FEATURE + b[1]] += incr;
    h[2 * FPFH_BINS_PER_FEATURE + b[2]] += incr;
}

/// The SPFH loop: per point its other neighbours, then `add(i, others, histogram, incr)`.
fn spfh_with(
    points: &[[f32; 3]],
    normals: &[[f32; 3]],
    nb: &Neighbourhoods,
    r2: f32,
    limit: usize,
    add: impl Fn(usize, &[u32], &mut [f32; FPFH_BINS], f32) + Sync,
) -> Vec<[f32; FPFH_BINS]> {
    debug_assert_eq!(points.len(), normals.len());
    (0..points.len())
        .into_par_iter()
        .map_init(Vec::new, |others: &mut Vec<u32>, i| {
            let mut h = [0f32; FPFH_BINS];
            others.clear();
            others.extend(
                nb.prefix(i, r2, limit)
                    .map(|(j, _)| j)
                    .filter(|&j| j as usize != i),
            );
            if others.is_empty() {
                return h;
            }
            let incr = 100.0 / others.len() as f32;
            add(i, others, &mut h, incr);
            h
        })
        .collect()
}

/// Adds the bins of the pairs `i -> others` eight at a time.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn add_pairs_x86(
    points: &[[f32; 3]],
    normals: &[[f32; 3]],
    i: usize,
    others: &[u32],
    h: &mut [f32; FPFH_BINS],
    incr: f32,
) {
    for chunk in others.chunks(8) {
        let (mut p2, mut n2) = ([[0f32; 8]; 3], [[0f32; 8]; 3]);
        for (l, &j) in chunk.iter().enumerate() {
            for c in 0..3 {
                p2[c][l] = points[j as usize][c];
                n2[c][l] = normals[j as usize][c];
            }
        }
        // SAFETY: the caller's AVX2. Lanes past the chunk hold zeros and are not read.
        let b = unsafe { crate::pair::x86::bins8(&points[i], &normals[i], &p2, &n2) };
        let lanes = b[0].iter().zip(&b[1]).zip(&b[2]).take(chunk.len());
        for ((&theta, &alpha), &phi) in lanes {
            add_bins(h, [theta, alpha, phi].map(|x| x as usize), incr);
        }
    }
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
