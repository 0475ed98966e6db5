//! Superpoint matching (docs/method.md §9): `S_ij = exp(-|f_i - f_j|^2)` on
//! L2-normalised features of the non-empty superpoints, dual normalisation
//! `S_ij^2 / (sum_k S_ik * sum_k S_kj)`, the top `feat` entries, then the top
//! `saliency` of those by `s_i + s_j`.

use d3former_common::saliency::top_k_indices;
use rayon::prelude::*;

/// One superpoint match (original superpoint indices).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SuperpointMatch {
    pub src: u32,
    pub tgt: u32,
    pub score: f32,
}

/// Dual-normalised score matrix.
///
/// # Shapes
/// `src`: `[m, c]`, `tgt`: `[n, c]` (rows unit length) -> `[m, n]`.
pub fn matching_scores(src: &[f32], tgt: &[f32], c: usize, dual: bool) -> Vec<f32> {
    let (m, n) = (src.len() / c.max(1), tgt.len() / c.max(1));
    let mut s = vec![0.0f32; m * n];
    // Rows in parallel; each entry is computed exactly as before (same order of sums).
    s.par_chunks_mut(n.max(1)).enumerate().for_each(|(i, row)| {
        let a = &src[i * c..(i + 1) * c];
        for (j, e) in row.iter_mut().enumerate() {
            let dot: f32 = a
                .iter()
                .zip(&tgt[j * c..(j + 1) * c])
                .map(|(a, b)| a * b)
                .sum();
            *e = (-(2.0 - 2.0 * dot).max(0.0)).exp();
        }
    });
    if dual {
        let rows: Vec<f32> = (0..m).map(|i| s[i * n..(i + 1) * n].iter().sum()).collect();
        let cols: Vec<f32> = (0..n).map(|j| (0..m).map(|i| s[i * n + j]).sum()).collect();
        for i in 0..m {
            for j in 0..n {
                s[i * n + j] = s[i * n + j] * s[i * n + j] / (rows[i] * cols[j]);
            }
        }
    }
    s
}

/// # Shapes
/// `src_feats`: `[n_s, c]`, `src_valid`: `[n_s]`, `src_saliency`: `[n_s]` (likewise
/// target) -> up to `feat` (or `saliency` when given) matches, by descending score.
#[allow(clippy::too_many_arguments)]
pub fn match_superpoints(
    src_feats: &[f32],
    src_valid: &[bool],
    tgt_feats: &[f32],
    tgt_valid: &[bool],
    c: usize,
    dual: bool,
    feat: usize,
    saliency: Option<(usize, &[f32], &[f32])>,
) -> Vec<SuperpointMatch> {
    let si: Vec<usize> = (0..src_valid.len()).filter(|&i| src_valid[i]).collect();
    let ti: Vec<usize> = (0..tgt_valid.len()).filter(|&j| tgt_valid[j]).collect();
    let gather = |f: &[f32], idx: &[usize]| {
        idx.iter()
            .flat_map(|&i| f[i * c..(i + 1) * c].iter().copied())
            .collect::<Vec<_>>()
    };
    let s = matching_scores(&gather(src_feats, &si), &gather(tgt_feats, &ti), c, dual);
    let n = ti.len();
    let mut matches: Vec<SuperpointMatch> = top_k_indices(&s, feat.min(s.len()))
        .into_iter()
        .map(|e| SuperpointMatch {
            src: si[e / n] as u32,
            tgt: ti[e % n] as u32,
            score: s[e],
        })
        .collect();
    if let Some((keep, s_src, s_tgt)) = saliency {
        let sal: Vec<f32> = matches
            .iter()
            .map(|m| s_src[m.src as usize] + s_tgt[m.tgt as usize])
            .collect();
        let mut kept = top_k_indices(&sal, keep.min(sal.len()));
        kept.sort_unstable(); // keep the score order
        matches = kept.into_iter().map(|k| matches[k]).collect();
    }
    matches
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dual_normalisation_by_hand() {
        // Orthonormal features: S = [[1, e^-2], [e^-2, 1]].
        let f = [1.0f32, 0.0, 0.0, 1.0];
        let s = matching_scores(&f, &f, 2, true);
        let e = (-2.0f32).exp();
        let want_diag = 1.0 / ((1.0 + e) * (1.0 + e));
        let want_off = e * e / ((1.0 + e) * (1.0 + e));
        assert!((s[0] - want_diag).abs() < 1e-6 && (s[1] - want_off).abs() < 1e-6);
        assert!((s[3] - want_diag).abs() < 1e-6);
    }

    #[test]
    fn empty_superpoints_removed_and_saliency_filter() {
        let f = [1.0f32, 0.0, 0.0, 1.0, 0.6, 0.8];
        // Target superpoint 1 is empty: nothing may match it.
        let m = match_superpoints(&f, &[true; 3], &f, &[true, false, true], 2, true, 9, None);
        assert_eq!(m.len(), 6);
        assert!(m.iter().all(|x| x.tgt != 1));
        assert_eq!((m[0].src, m[0].tgt), (0, 0));
        // Keep 2 of the top 4 by saliency: source 2 is the most salient.
        let (ss, st) = ([0.0f32, 0.1, 5.0], [0.0f32, 0.0, 1.0]);
        let k = match_superpoints(
            &f,
            &[true; 3],
            &f,
            &[true, false, true],
            2,
            true,
            4,
            Some((2, &ss, &st)),
        );
        assert_eq!(k.len(), 2);
        assert!(k.iter().all(|x| x.src == 2));
        assert!(k[0].score >= k[1].score);
    }
}
