//! Dense correspondences from one patch pair's matching confidences: mutual
//! top-k with confidence above a threshold (GeoTransformer's
//! `compute_correspondence_matrix`), and D3Former's re-filtering by confidence
//! then point saliency (docs/method.md §9).

use d3former_common::saliency::top_k_indices;

/// A dense correspondence by patch slot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PatchCorr {
    /// Row (target patch slot) and column (source patch slot).
    pub row: u32,
    pub col: u32,
    pub confidence: f32,
}

/// Top-`k` indices of a strided sequence (largest first, ties by index).
fn top_k_strided(values: impl Iterator<Item = f32>, k: usize) -> Vec<usize> {
    let v: Vec<f32> = values.collect();
    top_k_indices(&v, k)
}

/// Mutual (or one-sided) top-k of a confidence matrix, row-major order.
///
/// # Shapes
/// `conf`: `[rows, cols]` (slack dropped, `exp` applied), masks `[rows]`, `[cols]`.
#[allow(clippy::needless_range_loop)] // i and j index conf, both hit maps and the masks at once
pub fn mutual_topk(
    conf: &[f32],
    rows: usize,
    cols: usize,
    row_mask: &[bool],
    col_mask: &[bool],
    k: usize,
    threshold: f32,
    mutual: bool,
) -> Vec<PatchCorr> {
    let mut from_rows = vec![false; rows * cols];
    let mut from_cols = vec![false; rows * cols];
    for i in 0..rows {
        for j in top_k_strided(conf[i * cols..(i + 1) * cols].iter().copied(), k.min(cols)) {
            from_rows[i * cols + j] = conf[i * cols + j] > threshold;
        }
    }
    for j in 0..cols {
        for i in top_k_strided((0..rows).map(|i| conf[i * cols + j]), k.min(rows)) {
            from_cols[i * cols + j] = conf[i * cols + j] > threshold;
        }
    }
    let mut out = Vec::new();
    for i in 0..rows {
        for j in 0..cols {
            let e = i * cols + j;
            let hit = if mutual {
                from_rows[e] && from_cols[e]
            } else {
                from_rows[e] || from_cols[e]
            };
            if hit && row_mask[i] && col_mask[j] {
                out.push(PatchCorr {
                    row: i as u32,
                    col: j as u32,
                    confidence: conf[e],
                });
            }
        }
    }
    out
}

/// Indices (in input order) of the correspondences kept by the two filters:
/// the `feat` most confident (all when `None`), then the `saliency` of those
/// with the largest `saliency[i]`.
///
/// # Shapes
/// `confidence`, `saliency`: `[n]` -> at most `min(feat, saliency)` sorted indices.
pub fn refilter(
    confidence: &[f32],
    saliency: Option<(&[f32], usize)>,
    feat: Option<usize>,
) -> Vec<usize> {
    let n = confidence.len();
    let mut kept = top_k_indices(confidence, feat.unwrap_or(n).min(n));
    if let Some((sal, keep)) = saliency {
        let s: Vec<f32> = kept.iter().map(|&i| sal[i]).collect();
        kept = top_k_indices(&s, keep.min(s.len()))
            .into_iter()
            .map(|t| kept[t])
            .collect();
    }
    kept.sort_unstable();
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mutual_top1_by_hand() {
        // Row 0 prefers col 0, row 1 prefers col 0 too; col 0 prefers row 1.
        let conf = [0.5f32, 0.2, 0.6, 0.1];
        let m = mutual_topk(&conf, 2, 2, &[true, true], &[true, true], 1, 0.05, true);
        assert_eq!(
            m,
            vec![PatchCorr {
                row: 1,
                col: 0,
                confidence: 0.6
            }]
        );
        // One-sided: row 0's choice (0, 0) and col 1's choice (0, 1) join.
        let o = mutual_topk(&conf, 2, 2, &[true, true], &[true, true], 1, 0.05, false);
        assert_eq!(
            o.iter().map(|c| (c.row, c.col)).collect::<Vec<_>>(),
            vec![(0, 0), (0, 1), (1, 0)]
        );
        // Threshold and masks.
        assert!(mutual_topk(&conf, 2, 2, &[true, true], &[true, true], 1, 0.7, true).is_empty());
        assert!(
            mutual_topk(&conf, 2, 2, &[false, true], &[true, true], 2, 0.05, true)
                .iter()
                .all(|c| c.row == 1)
        );
    }

    #[test]
    fn refilter_counts() {
        let conf: Vec<f32> = (0..10).map(|x| x as f32).collect();
        let sal: Vec<f32> = (0..10).map(|x| (x % 3) as f32).collect();
        // Top 5 by confidence: 9..5; top 2 of those by saliency: 8 (2), 5 (2).
        assert_eq!(refilter(&conf, Some((&sal, 2)), Some(5)), vec![5, 8]);
        assert_eq!(refilter(&conf, None, Some(3)), vec![7, 8, 9]);
        assert_eq!(refilter(&conf, Some((&sal, 20)), None).len(), 10);
    }
}
