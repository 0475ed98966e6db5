//! D3Feat's saliency score on a feature map (docs/method.md §6), shared by FEDL
//! (superpoint features) and RKDL (dense features).
//!
//! For the features `F` of one or more clouds (each `[n, c]` row-major) and each
//! point's radius neighbourhood `N(i)` (a [`NeighborTable`] row; padding entries,
//! the shadow index, are skipped; `i` itself counts as a neighbour):
//!
//! 1. `F <- (F - min F) / (max (F - min F) + 1e-6)`, min and max taken over all
//!    clouds together, so scores are comparable across the pair;
//! 2. `alpha_ik = softplus(F_ik - mean_{j in N(i)} F_jk)`;
//! 3. `beta_ik = F_ik / (max_t F_it + 1e-6)`;
//! 4. `s_i = max_k alpha_ik * beta_ik`.

use rayon::prelude::*;
use thiserror::Error;

use crate::geometry::NeighborTable;

/// Errors from inconsistent saliency inputs.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum SaliencyError {
    #[error(
        "cloud {cloud}: feature buffer of {len} values is not a multiple of {channels} channels"
    )]
    BadFeatureLength {
        cloud: usize,
        len: usize,
        channels: usize,
    },
    #[error("cloud {cloud}: {rows} feature rows but the neighbour table has {queries} queries over {support} points")]
    TableMismatch {
        cloud: usize,
        rows: usize,
        queries: usize,
        support: usize,
    },
    #[error("cloud {cloud}: non-finite feature at row {row}")]
    NonFinite { cloud: usize, row: usize },
    #[error("channel count must be positive")]
    ZeroChannels,
}

/// The features and neighbourhoods of one cloud.
#[derive(Clone, Copy, Debug)]
pub struct SaliencyInput<'a> {
    /// `[n, channels]` row-major features.
    pub feats: &'a [f32],
    /// `[n, k]` neighbours of each point among the same `n` points.
    pub neighbors: &'a NeighborTable,
}

#[inline]
fn softplus(x: f32) -> f32 {
    // Stable: log(1 + e^x) = max(x, 0) + log1p(e^-|x|).
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

/// [`joint_saliency`] of a pair: the source's and the target's scores, each cloud given as
/// its `[n, channels]` features and neighbour table.
pub fn pair_saliency(
    (source_feats, source_nbrs): (&[f32], &NeighborTable),
    (target_feats, target_nbrs): (&[f32], &NeighborTable),
    channels: usize,
) -> Result<(Vec<f32>, Vec<f32>), SaliencyError> {
    let input = |feats, neighbors| SaliencyInput { feats, neighbors };
    let mut scores = joint_saliency(
        &[
            input(source_feats, source_nbrs),
            input(target_feats, target_nbrs),
        ],
        channels,
    )?;
    let target = scores.pop().unwrap_or_default();
    Ok((scores.pop().unwrap_or_default(), target))
}

/// Joint saliency of several clouds' features (normalised over all of them).
///
/// # Shapes
/// each `inputs[b].feats`: `[n_b, channels]`; returns one `[n_b]` score vector per
/// input, each score in `[0, ln 2 + 1]`-ish range (`alpha <= softplus(1)`, `beta <= 1`).
pub fn joint_saliency(
    inputs: &[SaliencyInput<'_>],
    channels: usize,
) -> Result<Vec<Vec<f32>>, SaliencyError> {
    if channels == 0 {
        return Err(SaliencyError::ZeroChannels);
    }
    let mut lo = f32::INFINITY;
    let mut hi = f32::NEG_INFINITY;
    for (cloud, inp) in inputs.iter().enumerate() {
        if inp.feats.len() % channels != 0 {
            return Err(SaliencyError::BadFeatureLength {
                cloud,
                len: inp.feats.len(),
                channels,
            });
        }
        let rows = inp.feats.len() / channels;
        let t = inp.neighbors;
        if t.num_queries != rows || t.num_support != rows {
            return Err(SaliencyError::TableMismatch {
                cloud,
                rows,
                queries: t.num_queries,
                support: t.num_support,
            });
        }
        if let Some(pos) = inp.feats.iter().position(|v| !v.is_finite()) {
            return Err(SaliencyError::NonFinite {
                cloud,
                row: pos / channels,
            });
        }
        for &v in inp.feats {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    let scale = 1.0 / (hi - lo + 1e-6);
    Ok(inputs
        .iter()
        .map(|inp| cloud_saliency(inp, channels, lo, scale))
        .collect())
}

/// Saliency of one cloud given the joint normalisation `(F - lo) * scale`.
///
/// The neighbour means are summed row by row (contiguous, vectorised) in neighbour order:
/// per channel the same additions in the same order as a channel-by-channel loop, so the
/// same bits.
///
/// The softplus (an `exp` and a `log1p` per channel, scalar libm calls) was most of the
/// time: ~18 ms of the real 3DMatch pair's RKDL in `d3former bench model`. Only the
/// channels that can hold the row's maximum need it exactly: [`SoftplusBound`] bounds
/// each channel's `alpha * beta` from above with a few multiply-adds, the channel of the
/// largest bound is evaluated exactly, and then only channels whose bound reaches that
/// value. The maximum of the same exact values is taken (a maximum does not depend on the
/// order), so the scores have the bits of evaluating every channel (test
/// `row_wise_sums_give_the_bits_of_the_channel_loop`).
fn cloud_saliency(inp: &SaliencyInput<'_>, c: usize, lo: f32, scale: f32) -> Vec<f32> {
    let rows = inp.feats.len() / c;
    let norm: Vec<f32> = inp.feats.iter().map(|&x| (x - lo) * scale).collect();
    let softplus_bound = SoftplusBound::new();
    (0..rows)
        .into_par_iter()
        .map_init(
            || (vec![0.0f32; c], vec![0.0f32; c]),
            |(sum, bound), i| {
                let f = &norm[i * c..(i + 1) * c];
                sum.fill(0.0);
                let mut count = 0usize;
                for &j in inp.neighbors.row(i) {
                    let j = j as usize;
                    if j < rows {
                        count += 1;
                        sum.iter_mut()
                            .zip(&norm[j * c..(j + 1) * c])
                            .for_each(|(s, x)| *s += x);
                    }
                }
                let row_max = f.iter().fold(0.0f32, |m, &x| m.max(x));
                // `x = f - mean` and `beta` exactly as the exact term below computes them.
                let x_beta = |k: usize| {
                    let mean = if count == 0 {
                        f[k]
                    } else {
                        sum[k] / count as f32
                    };
                    (f[k] - mean, f[k] / (row_max + 1e-6))
                };
                let exact = |k: usize| {
                    let (x, beta) = x_beta(k);
                    softplus(x) * beta
                };
                let (mut top, mut top_bound) = (0usize, f32::NEG_INFINITY);
                for (k, b) in bound.iter_mut().enumerate() {
                    let (x, beta) = x_beta(k);
                    *b = softplus_bound.at(x) * beta;
                    if *b > top_bound {
                        (top, top_bound) = (k, *b);
                    }
                }
                let mut best = 0.0f32.max(exact(top));
                for (k, &b) in bound.iter().enumerate() {
                    if k != top && b >= best {
                        best = best.max(exact(k));
                    }
                }
                best
            },
        )
        .collect()
}

/// Chord segments of [`SoftplusBound`] over `[-1, 1]`.
const BOUND_SEGMENTS: usize = 16;

/// An upper bound of [`softplus`]`(x)` (with margin for its rounding): on `[-1, 1]` (every
/// `f - mean` of features normalised to `[0, 1]`) the chords of the convex function over
/// [`BOUND_SEGMENTS`] equal segments (at most 0.002 above it), raised by `1e-4`; `+inf`
/// elsewhere, so that such channels are always evaluated.
struct SoftplusBound {
    /// softplus at the segments' ends.
    y: [f32; BOUND_SEGMENTS + 1],
}

impl SoftplusBound {
    fn new() -> Self {
        let y = std::array::from_fn(|e| {
            let x = -1.0 + 2.0 * e as f64 / BOUND_SEGMENTS as f64;
            (x.max(0.0) + (-x.abs()).exp().ln_1p()) as f32
        });
        Self { y }
    }

    #[inline]
    fn at(&self, x: f32) -> f32 {
        if !(-1.0..=1.0).contains(&x) {
            return f32::INFINITY;
        }
        let t = (x + 1.0) * (BOUND_SEGMENTS as f32 / 2.0);
        let s = (t as usize).min(BOUND_SEGMENTS - 1);
        let (y0, y1) = (self.y[s], self.y[s + 1]);
        y0 + (y1 - y0) * (t - s as f32) + 1e-4
    }
}

/// Indices of the top `fraction` of `scores` (at least one when non-empty),
/// as a mask. Ties are broken by the lower index, so the result is deterministic.
///
/// # Shapes
/// `scores`: `[n]` -> `[n]` mask, `round(fraction * n)` entries true (clamped to `1..=n`).
pub fn top_fraction_mask(scores: &[f32], fraction: f32) -> Vec<bool> {
    let n = scores.len();
    let mut mask = vec![false; n];
    if n == 0 {
        return mask;
    }
    let keep = ((fraction.clamp(0.0, 1.0) * n as f32).round() as usize).clamp(1, n);
    for i in top_k_indices(scores, keep) {
        mask[i] = true;
    }
    mask
}

/// The indices of the `k` largest scores, largest first, ties by lower index
/// (NaN sorts last).
///
/// `O(n + k log k)`: a selection puts the `k` first (in this total order) in front, then
/// only those are sorted; the same indices in the same order as sorting all `n`.
pub fn top_k_indices(scores: &[f32], k: usize) -> Vec<usize> {
    let cmp = |a: &usize, b: &usize| desc(scores[*a], scores[*b]).then(a.cmp(b));
    let mut order: Vec<usize> = (0..scores.len()).collect();
    let k = k.min(order.len());
    if k == 0 {
        return Vec::new();
    }
    if k < order.len() {
        order.select_nth_unstable_by(k - 1, cmp);
        order.truncate(k);
    }
    order.sort_unstable_by(cmp);
    order
}

/// Descending comparison with NaN last.
fn desc(a: f32, b: f32) -> std::cmp::Ordering {
    match (a.is_nan(), b.is_nan()) {
        (true, true) => std::cmp::Ordering::Equal,
        (true, false) => std::cmp::Ordering::Greater,
        (false, true) => std::cmp::Ordering::Less,
        _ => b.partial_cmp(&a).unwrap_or(std::cmp::Ordering::Equal),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(rows: &[&[u32]], k: usize, n: usize) -> NeighborTable {
        let mut indices = Vec::new();
        for r in rows {
            indices.extend_from_slice(r);
            indices.extend(std::iter::repeat_n(n as u32, k - r.len()));
        }
        NeighborTable {
            indices,
            num_queries: rows.len(),
            k,
            num_support: n,
        }
    }

    #[test]
    fn hand_made_feature_map() {
        // Two points, two channels, each the other's neighbour; values already in [0, 1].
        let feats = [1.0f32, 0.0, 0.0, 0.5];
        let t = table(&[&[0, 1], &[1, 0]], 3, 2);
        let s = joint_saliency(
            &[SaliencyInput {
                feats: &feats,
                neighbors: &t,
            }],
            2,
        )
        .unwrap();
        let scale = 1.0 / (1.0 + 1e-6);
        // Point 0: channel 0: f = 1, mean 0.5, alpha = softplus(0.5), beta = 1.
        let s0 = softplus(0.5 * scale) * (scale / (scale + 1e-6));
        // Point 1: channel 1: f = .5, mean .25, alpha = softplus(.25), beta = 1;
        // channel 0: f = 0 -> 0.
        let s1 = softplus(0.25 * scale) * (0.5 * scale / (0.5 * scale + 1e-6));
        assert!((s[0][0] - s0).abs() < 1e-6, "{} vs {}", s[0][0], s0);
        assert!((s[0][1] - s1).abs() < 1e-6, "{} vs {}", s[0][1], s1);
        assert!((softplus(0.5) - 0.974_077_3).abs() < 1e-6);
    }

    /// The channel-by-channel loop the row-wise sum replaced (the formula as written).
    fn channel_loop(inp: &SaliencyInput<'_>, c: usize, lo: f32, scale: f32) -> Vec<f32> {
        let rows = inp.feats.len() / c;
        let norm = |row: usize, k: usize| (inp.feats[row * c + k] - lo) * scale;
        (0..rows)
            .map(|i| {
                let nbrs: Vec<usize> = inp
                    .neighbors
                    .row(i)
                    .iter()
                    .map(|&j| j as usize)
                    .filter(|&j| j < rows)
                    .collect();
                let row_max = (0..c).fold(0.0f32, |m, k| m.max(norm(i, k)));
                (0..c).fold(0.0f32, |best, k| {
                    let f = norm(i, k);
                    let mean = match nbrs.is_empty() {
                        true => f,
                        false => nbrs.iter().map(|&j| norm(j, k)).sum::<f32>() / nbrs.len() as f32,
                    };
                    best.max(softplus(f - mean) * (f / (row_max + 1e-6)))
                })
            })
            .collect()
    }

    #[test]
    fn the_softplus_bound_is_above_softplus_on_its_range_and_infinite_outside() {
        let bound = SoftplusBound::new();
        let n = 200_000;
        for e in 0..=n {
            let x = -1.0 + 2.0 * e as f32 / n as f32;
            let (b, s) = (bound.at(x), softplus(x));
            assert!(b >= s && b - s < 0.003, "x {x}: bound {b}, softplus {s}");
        }
        for x in [-1.0f32, 1.0, -0.5, 0.0, 0.5, f32::EPSILON, -f32::EPSILON] {
            assert!(bound.at(x) >= softplus(x), "x {x}");
        }
        for x in [1.0000001f32, -1.0000001, 3.0, -7.0] {
            assert_eq!(bound.at(x), f32::INFINITY, "x {x}");
        }
    }

    #[test]
    fn row_wise_sums_give_the_bits_of_the_channel_loop() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (n, c, k) = (300, 37, 9);
        let feats: Vec<f32> = (0..n * c).map(|_| rng.random_range(-3.0f32..2.0)).collect();
        // Random neighbours, some rows padded, one row all padding.
        let rows: Vec<Vec<u32>> = (0..n)
            .map(|i| match i {
                7 => vec![],
                _ => (0..rng.random_range(1..=k))
                    .map(|_| rng.random_range(0..n as u32))
                    .collect(),
            })
            .collect();
        let refs: Vec<&[u32]> = rows.iter().map(Vec::as_slice).collect();
        let t = table(&refs, k, n);
        let inp = SaliencyInput {
            feats: &feats,
            neighbors: &t,
        };
        let (lo, hi) = feats
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        let scale = 1.0 / (hi - lo + 1e-6);
        let got = cloud_saliency(&inp, c, lo, scale);
        let want = channel_loop(&inp, c, lo, scale);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&got), bits(&want));
    }

    #[test]
    fn normalisation_is_joint_and_shift_invariant() {
        let a = [3.0f32, 1.0, 2.0, 5.0];
        let b = [-1.0f32, 4.0];
        let ta = table(&[&[0, 1], &[1, 0]], 2, 2);
        let tb = table(&[&[0]], 2, 1);
        let s = joint_saliency(
            &[
                SaliencyInput {
                    feats: &a,
                    neighbors: &ta,
                },
                SaliencyInput {
                    feats: &b,
                    neighbors: &tb,
                },
            ],
            2,
        )
        .unwrap();
        let shift = |v: &[f32]| v.iter().map(|x| x * 2.0 + 10.0).collect::<Vec<_>>();
        let (a2, b2) = (shift(&a), shift(&b));
        let s2 = joint_saliency(
            &[
                SaliencyInput {
                    feats: &a2,
                    neighbors: &ta,
                },
                SaliencyInput {
                    feats: &b2,
                    neighbors: &tb,
                },
            ],
            2,
        )
        .unwrap();
        for (x, y) in s.iter().flatten().zip(s2.iter().flatten()) {
            assert!((x - y).abs() < 1e-5);
        }
        // A lone point (only itself as neighbour) has alpha = softplus(0) = ln 2,
        // beta = 1 on its largest channel: b's row = (-1, 4) -> normalised (0, 5/6).
        assert!((s[1][0] - std::f32::consts::LN_2).abs() < 1e-4);
    }

    #[test]
    fn rejects_inconsistent_inputs() {
        let t = table(&[&[0]], 1, 1);
        let e = joint_saliency(
            &[SaliencyInput {
                feats: &[1.0, 2.0, 3.0],
                neighbors: &t,
            }],
            2,
        );
        assert!(matches!(e, Err(SaliencyError::BadFeatureLength { .. })));
        let e = joint_saliency(
            &[SaliencyInput {
                feats: &[1.0, 2.0, 3.0, 4.0],
                neighbors: &t,
            }],
            2,
        );
        assert!(matches!(e, Err(SaliencyError::TableMismatch { .. })));
    }

    #[test]
    fn top_fraction_counts_and_ties() {
        let s = [0.1, 0.9, 0.5, 0.5, 0.2];
        assert_eq!(
            top_fraction_mask(&s, 0.4),
            vec![false, true, true, false, false]
        );
        assert_eq!(top_fraction_mask(&s, 0.0).iter().filter(|m| **m).count(), 1);
        assert_eq!(top_k_indices(&[1.0, f32::NAN, 2.0], 3), vec![2, 0, 1]);
    }

    #[test]
    fn top_k_equals_the_head_of_a_full_sort() {
        // Many ties (values in 0..20), a few NaN, every k.
        let s: Vec<f32> = (0..500u32)
            .map(|i| {
                if i % 97 == 5 {
                    f32::NAN
                } else {
                    ((i * 2654435761u32) >> 27) as f32
                }
            })
            .collect();
        let mut full: Vec<usize> = (0..s.len()).collect();
        full.sort_by(|&a, &b| desc(s[a], s[b]).then(a.cmp(&b)));
        for k in [0, 1, 2, 7, 100, 499, 500, 600] {
            assert_eq!(top_k_indices(&s, k), full[..k.min(500)].to_vec(), "k = {k}");
        }
    }
}
