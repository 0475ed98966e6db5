//! The kernels of [`crate::lookup_op::GeoScores`]: one row of the position scores,
//! `s[h, i, j] = qt[h, i] . r_ij` for every `j`, with `r_ij = lerp_D(rho_ij) + reduce_m
//! lerp_A(theta_ij^m)` interpolated on the fly ([`scores_row`]), and the gradients of a
//! range of rows ([`scores_grad_rows`]).
//!
//! Per pair, one pass over the channels in 8-lane chunks does the `k` angle lerps and
//! their reduction, the distance lerp, `r`, and every head's multiply-add, all in
//! registers (`H` accumulators; `r` is never stored). An unfused loop that stores the
//! reduction and `r` and then takes one dot product per head ran at 17 % of the matmul
//! peak on the real 3DMatch pair (`d3former bench model`, `geo_scores`), bound by those
//! loads and stores; a fused loop in plain Rust over `[f32; 8]` arrays was not
//! vectorised by the compiler (scalar `vmulss` / `vaddss` in `perf annotate`) and ran
//! 2x slower still. So the x86 path is written with AVX2 + FMA intrinsics.
//!
//! Both paths compute, per lane, the same operations in the same order: fused
//! multiply-adds (`f32::mul_add` in the portable path, correctly rounded like
//! `vfmadd`), the max as `if x > a { x } else { a }` (what `vmaxps(x, a)` returns), and
//! the lanes summed as the tree of [`hsum`]. So the scores are bit-identical on any
//! CPU (test `the_x86_and_portable_rows_are_bit_identical`).

use crate::config::AngleReduction;
use crate::lookup_op::{Blocks, GeoLookup};
use crate::simd::LANES;

/// Row `i` of the scores, `[H, n]` (head-major).
pub(crate) fn scores_row(
    lk: &GeoLookup,
    qt: &[f32],
    bd: &Blocks,
    ba: &Blocks,
    heads: usize,
    i: usize,
) -> Vec<f32> {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has AVX2 and FMA (checked just above), the only requirement
        // of `x86::scores_row` beyond its arguments' (which it checks itself; shapes
        // it is not built for take the portable path).
        return unsafe { x86::scores_row(lk, qt, bd, ba, heads, i) };
    }
    portable_row(lk, qt, bd, ba, heads, i)
}

/// The 8 lanes summed as a fixed tree (both paths).
#[inline(always)]
fn hsum(a: [f32; LANES]) -> f32 {
    ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]))
}

/// `(init, scale)` of the reduction: the max starts at `-inf` and adds `r = lerp_D +
/// max`; the mean starts at 0 and adds `r = mean * (1 / k) + lerp_D` (one multiply-add).
fn reduction_constants(lk: &GeoLookup) -> (f32, f32) {
    match lk.reduction {
        AngleReduction::Max => (f32::NEG_INFINITY, 1.0),
        AngleReduction::Mean => (0.0, 1.0 / lk.geo.k.max(1) as f32),
    }
}

/// The portable path, any `d` and head count: lane `c % 8` of channel `c` goes to
/// accumulator lane `c % 8`, as in the x86 path.
pub(crate) fn portable_row(
    lk: &GeoLookup,
    qt: &[f32],
    bd: &Blocks,
    ba: &Blocks,
    heads: usize,
    i: usize,
) -> Vec<f32> {
    let (n, k, d) = (lk.geo.n, lk.geo.k, bd.d);
    let is_max = lk.reduction == AngleReduction::Max;
    let (init, scale) = reduction_constants(lk);
    let mut out = vec![0.0f32; heads * n];
    let mut acc = vec![[0.0f32; LANES]; heads];
    let mut angles: Vec<(&[f32], &[f32], f32)> = Vec::with_capacity(k);
    for j in 0..n {
        let p = i * n + j;
        acc.iter_mut().for_each(|a| *a = [0.0; LANES]);
        let (dist, ddist, td) = bd.lookup(lk.geo.rho[p]);
        angles.clear();
        angles.extend(
            lk.geo.theta[p * k..(p + 1) * k]
                .iter()
                .map(|&x| ba.lookup(x)),
        );
        for c in 0..d {
            let mut red = init;
            for &(v, dv, t) in &angles {
                let x = t.mul_add(dv[c], v[c]);
                red = match is_max {
                    true if x > red => x,
                    true => red,
                    false => red + x,
                };
            }
            let lerp_d = td.mul_add(ddist[c], dist[c]);
            let r = match is_max {
                true => lerp_d + red,
                false => red.mul_add(scale, lerp_d),
            };
            for (h, a) in acc.iter_mut().enumerate() {
                let q = qt[(h * n + i) * d + c];
                a[c % LANES] = q.mul_add(r, a[c % LANES]);
            }
        }
        for (h, a) in acc.iter().enumerate() {
            out[h * n + j] = hsum(*a);
        }
    }
    out
}

/// Where [`scores_grad_rows`] puts its gradients: `dq` rows `[hi - lo, H, d]` (written)
/// and both tables' partial sums (`[rows, d]` each, added to).
pub(crate) struct GradOut<'a> {
    pub dq: &'a mut [f32],
    pub table_d: &'a mut [f32],
    pub table_a: &'a mut [f32],
}

/// Gradients from rows `lo..hi` of `dL/ds` (`g`, `[H, n, n]`), added into `out`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn scores_grad_rows(
    lk: &GeoLookup,
    q: &[f32],
    bd: &Blocks,
    ba: &Blocks,
    g: &[f32],
    heads: usize,
    (lo, hi): (usize, usize),
    out: GradOut<'_>,
) {
    let d = bd.d;
    assert!(
        out.dq.len() == (hi - lo) * heads * d
            && out.table_d.len() == bd.rows() * d
            && out.table_a.len() == ba.rows() * d,
        "geo-scores backward: output sizes"
    );
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has AVX2 and FMA (checked just above), the only requirement
        // of `x86::scores_grad_rows` beyond its arguments' (checked above and inside).
        return unsafe { x86::scores_grad_rows(lk, q, bd, ba, g, heads, (lo, hi), out) };
    }
    portable_grad_rows(lk, q, bd, ba, g, heads, (lo, hi), out)
}

/// The portable backward, any shape; per channel the operations of the x86 path.
#[allow(clippy::too_many_arguments)]
pub(crate) fn portable_grad_rows(
    lk: &GeoLookup,
    q: &[f32],
    bd: &Blocks,
    ba: &Blocks,
    g: &[f32],
    heads: usize,
    (lo, hi): (usize, usize),
    out: GradOut<'_>,
) {
    let (n, k, d) = (lk.geo.n, lk.geo.k, bd.d);
    let is_max = lk.reduction == AngleReduction::Max;
    let (init, scale) = reduction_constants(lk);
    let GradOut {
        dq,
        table_d: gd,
        table_a: ga,
    } = out;
    let mut angles: Vec<(&[f32], &[f32], usize, f32)> = Vec::with_capacity(k);
    for i in lo..hi {
        let dq_i = &mut dq[(i - lo) * heads * d..(i - lo + 1) * heads * d];
        dq_i.fill(0.0);
        for j in 0..n {
            let p = i * n + j;
            angles.clear();
            for &theta in &lk.geo.theta[p * k..(p + 1) * k] {
                let (cm, t) = ba.cell(theta);
                let (v, dv) = ba.block(cm);
                angles.push((v, dv, cm, t));
            }
            let (cd, td) = bd.cell(lk.geo.rho[p]);
            let (dist, ddist) = bd.block(cd);
            let gh: Vec<f32> = (0..heads).map(|h| g[(h * n + i) * n + j]).collect();
            for c in 0..d {
                let (mut red, mut win) = (init, 0usize);
                for (m, &(v, dv, _, t)) in angles.iter().enumerate() {
                    let x = t.mul_add(dv[c], v[c]);
                    if !is_max {
                        red += x;
                    } else if x > red {
                        (red, win) = (x, m);
                    }
                }
                let lerp_d = td.mul_add(ddist[c], dist[c]);
                let r = match is_max {
                    true => lerp_d + red,
                    false => red.mul_add(scale, lerp_d),
                };
                let mut grad = 0.0f32;
                for (h, &gh) in gh.iter().enumerate() {
                    grad = gh.mul_add(q[(h * n + i) * d + c], grad);
                    dq_i[h * d + c] = gh.mul_add(r, dq_i[h * d + c]);
                }
                let (lo_d, hi_d) = (cd * d + c, (cd + 1) * d + c);
                gd[lo_d] = (1.0 - td).mul_add(grad, gd[lo_d]);
                gd[hi_d] = td.mul_add(grad, gd[hi_d]);
                for (m, &(_, _, cm, t)) in angles.iter().enumerate() {
                    let gm = match is_max {
                        true if m == win => grad,
                        true => 0.0,
                        false => grad * scale,
                    };
                    let (lo_a, hi_a) = (cm * d + c, (cm + 1) * d + c);
                    ga[lo_a] = (1.0 - t).mul_add(gm, ga[lo_a]);
                    ga[hi_a] = t.mul_add(gm, ga[hi_a]);
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::{hsum, reduction_constants, GradOut};
    use crate::config::AngleReduction;
    use crate::lookup_op::{Blocks, GeoLookup};
    use crate::simd::LANES;

    /// # Safety
    /// The CPU must have AVX2 and FMA. Shapes the monomorphised kernels are not built
    /// for (`d % 8 != 0`, heads other than 1, 2, 4, 8, more than 4 angles) take the
    /// portable path.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn scores_row(
        lk: &GeoLookup,
        qt: &[f32],
        bd: &Blocks,
        ba: &Blocks,
        heads: usize,
        i: usize,
    ) -> Vec<f32> {
        macro_rules! dispatch {
            ($(($h:literal, $k:literal)),*) => {
                match (heads, lk.geo.k, lk.reduction == AngleReduction::Max) {
                    $(
                        ($h, $k, true) => row::<$h, $k, true>(lk, qt, bd, ba, i),
                        ($h, $k, false) => row::<$h, $k, false>(lk, qt, bd, ba, i),
                    )*
                    _ => super::portable_row(lk, qt, bd, ba, heads, i),
                }
            };
        }
        if !bd.d.is_multiple_of(LANES) {
            return super::portable_row(lk, qt, bd, ba, heads, i);
        }
        dispatch!(
            (1, 1),
            (1, 2),
            (1, 3),
            (1, 4),
            (2, 1),
            (2, 2),
            (2, 3),
            (2, 4),
            (4, 1),
            (4, 2),
            (4, 3),
            (4, 4),
            (8, 1),
            (8, 2),
            (8, 3),
            (8, 4)
        )
    }

    /// `H` heads, `K` angles per pair, the max (`MAX`) or mean reduction; `d % 8 == 0`.
    #[target_feature(enable = "avx2,fma")]
    fn row<const H: usize, const K: usize, const MAX: bool>(
        lk: &GeoLookup,
        qt: &[f32],
        bd: &Blocks,
        ba: &Blocks,
        i: usize,
    ) -> Vec<f32> {
        let (n, d) = (lk.geo.n, bd.d);
        assert!(d.is_multiple_of(LANES) && lk.geo.k == K);
        let (init, scale) = reduction_constants(lk);
        let (init, scale) = (_mm256_set1_ps(init), _mm256_set1_ps(scale));
        let mut qi = vec![0.0f32; H * d];
        interleave::<H>(qt, n, d, i, &mut qi);
        let mut out = vec![0.0f32; H * n];
        for j in 0..n {
            let a = pair::<K>(lk, bd, ba, i * n + j);
            let mut acc = [_mm256_setzero_ps(); H];
            for c8 in 0..d / LANES {
                let c = c8 * LANES;
                // SAFETY: `c + 8 <= d` (`c8 < d / 8`) and `pair` checked that every
                // slice holds `d` channels.
                let ra = unsafe { a.r_win::<MAX>(c, init, scale).0 };
                for (h, acc) in acc.iter_mut().enumerate() {
                    // SAFETY: `qi` holds `H d` values; this reads below `(c8 + 1) H 8`.
                    let q = unsafe { load(&qi, (c8 * H + h) * LANES) };
                    *acc = _mm256_fmadd_ps(q, ra, *acc);
                }
            }
            for (h, a) in acc.iter().enumerate() {
                out[h * n + j] = sum_lanes(*a);
            }
        }
        out
    }

    /// Row `i` of every head of `q` (`[H, n, d]`) interleaved by chunk into `qi`:
    /// `qi[(c / 8 * H + h) * 8 + c % 8] = q[h, i, c]`, so that one chunk's `H` query
    /// vectors are adjacent.
    fn interleave<const H: usize>(q: &[f32], n: usize, d: usize, i: usize, qi: &mut [f32]) {
        for h in 0..H {
            let row = &q[(h * n + i) * d..(h * n + i + 1) * d];
            for (c8, x) in row.chunks_exact(LANES).enumerate() {
                qi[(c8 * H + h) * LANES..(c8 * H + h + 1) * LANES].copy_from_slice(x);
            }
        }
    }

    /// One pair's table blocks: `K` angle cells and the distance cell.
    struct Pair<'a, const K: usize> {
        ang: [(&'a [f32], &'a [f32]); K],
        t: [__m256; K],
        dist: (&'a [f32], &'a [f32]),
        td: __m256,
        /// The table rows (cells) and weights, for the backward's scatter.
        cells: [(usize, f32); K],
        dist_cell: (usize, f32),
    }

    /// The cells of pair `p`; panics unless every block holds `d` channels (the bound
    /// of [`Pair::r_win`]'s loads).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn pair<'a, const K: usize>(
        lk: &GeoLookup,
        bd: &'a Blocks,
        ba: &'a Blocks,
        p: usize,
    ) -> Pair<'a, K> {
        // Plain loops, no closures: a closure was not inlined into the AVX2 function
        // (a call and a `vzeroupper` per angle, 15 % of the kernel).
        let empty: &[f32] = &[];
        let mut ang = [(empty, empty); K];
        let mut t = [_mm256_setzero_ps(); K];
        let mut cells = [(0, 0.0); K];
        for m in 0..K {
            let (cm, tm) = ba.cell(lk.geo.theta[p * K + m]);
            ang[m] = ba.block(cm);
            t[m] = _mm256_set1_ps(tm);
            cells[m] = (cm, tm);
        }
        let (cd, td) = bd.cell(lk.geo.rho[p]);
        let (dist, ddist) = bd.block(cd);
        let d = bd.d;
        assert!(ang.iter().all(|(v, dv)| v.len() == d && dv.len() == d));
        assert!(dist.len() == d && ddist.len() == d && ba.d == d);
        Pair {
            ang,
            t,
            dist: (dist, ddist),
            td: _mm256_set1_ps(td),
            cells,
            dist_cell: (cd, td),
        }
    }

    impl<const K: usize> Pair<'_, K> {
        /// `r` of channels `c..c + 8` (the angle lerps reduced in order `m = 0..K`, as
        /// `vmaxps(x, red)`: x where x > red, else red; plus the distance lerp) and, for
        /// the max, the winner `m` per lane (as f32; 0 for the mean). The forward uses
        /// `r` alone; the winner's compare and blend are then dead code, removed once
        /// inlined.
        ///
        /// # Safety
        /// `c + 8 <= d`.
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn r_win<const MAX: bool>(
            &self,
            c: usize,
            init: __m256,
            scale: __m256,
        ) -> (__m256, __m256) {
            let (mut red, mut win) = (init, _mm256_setzero_ps());
            for m in 0..K {
                // SAFETY: every block holds `d` channels (checked in `pair`), `c + 8 <= d`.
                let x = unsafe {
                    _mm256_fmadd_ps(self.t[m], load(self.ang[m].1, c), load(self.ang[m].0, c))
                };
                if MAX {
                    let better = _mm256_cmp_ps::<_CMP_GT_OQ>(x, red);
                    win = _mm256_blendv_ps(win, _mm256_set1_ps(m as f32), better);
                    red = _mm256_max_ps(x, red);
                } else {
                    red = _mm256_add_ps(red, x);
                }
            }
            // SAFETY: as above.
            let lerp_d =
                unsafe { _mm256_fmadd_ps(self.td, load(self.dist.1, c), load(self.dist.0, c)) };
            let r = if MAX {
                _mm256_add_ps(lerp_d, red)
            } else {
                _mm256_fmadd_ps(red, scale, lerp_d)
            };
            (r, win)
        }
    }

    /// # Safety
    /// The CPU must have AVX2 and FMA. Shapes the monomorphised kernels are not built
    /// for take the portable path.
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn scores_grad_rows(
        lk: &GeoLookup,
        q: &[f32],
        bd: &Blocks,
        ba: &Blocks,
        g: &[f32],
        heads: usize,
        rows: (usize, usize),
        out: GradOut<'_>,
    ) {
        macro_rules! dispatch {
            ($(($h:literal, $k:literal)),*) => {
                match (heads, lk.geo.k, lk.reduction == AngleReduction::Max) {
                    $(
                        ($h, $k, true) => grad_rows::<$h, $k, true>(lk, q, bd, ba, g, rows, out),
                        ($h, $k, false) => grad_rows::<$h, $k, false>(lk, q, bd, ba, g, rows, out),
                    )*
                    _ => super::portable_grad_rows(lk, q, bd, ba, g, heads, rows, out),
                }
            };
        }
        if !bd.d.is_multiple_of(LANES) {
            return super::portable_grad_rows(lk, q, bd, ba, g, heads, rows, out);
        }
        dispatch!((1, 3), (2, 3), (4, 3), (8, 3), (4, 1), (4, 2), (4, 4))
    }

    #[target_feature(enable = "avx2,fma")]
    fn grad_rows<const H: usize, const K: usize, const MAX: bool>(
        lk: &GeoLookup,
        q: &[f32],
        bd: &Blocks,
        ba: &Blocks,
        g: &[f32],
        (lo, hi): (usize, usize),
        out: GradOut<'_>,
    ) {
        let (n, d) = (lk.geo.n, bd.d);
        assert!(d.is_multiple_of(LANES) && lk.geo.k == K);
        let (init, scale) = reduction_constants(lk);
        let (init, scale) = (_mm256_set1_ps(init), _mm256_set1_ps(scale));
        let GradOut {
            dq,
            table_d: gd,
            table_a: ga,
        } = out;
        // Row `i`'s queries and their gradient, interleaved by chunk ([`interleave`]).
        let (mut qi, mut dqi) = (vec![0.0f32; H * d], vec![0.0f32; H * d]);
        for i in lo..hi {
            interleave::<H>(q, n, d, i, &mut qi);
            dqi.fill(0.0);
            for j in 0..n {
                let a = pair::<K>(lk, bd, ba, i * n + j);
                let gh: [__m256; H] =
                    std::array::from_fn(|h| _mm256_set1_ps(g[(h * n + i) * n + j]));
                // Every scattered row lies inside its table: cells are below `segments`
                // (`Blocks::cell`), so `cell + 1 < rows`.
                assert!(a.dist_cell.0 + 1 < bd.rows());
                assert!(a.cells.iter().all(|&(cm, _)| cm + 1 < ba.rows()));
                for c8 in 0..d / LANES {
                    let c = c8 * LANES;
                    // SAFETY (all loads and stores of this loop): `c + 8 <= d`; the
                    // blocks hold `d` channels (checked in `pair`); `qi`, `dqi` hold
                    // `H d` and are read below `(c8 + 1) H 8`; table rows `cell` and
                    // `cell + 1` exist (asserted above), so `(cell + 1) d + c + 8 <= rows d`.
                    unsafe {
                        let (r, win) = a.r_win::<MAX>(c, init, scale);
                        let mut grad = _mm256_setzero_ps();
                        for (h, gh) in gh.iter().enumerate() {
                            let at = (c8 * H + h) * LANES;
                            grad = _mm256_fmadd_ps(*gh, load(&qi, at), grad);
                            let dqv = _mm256_fmadd_ps(*gh, r, load(&dqi, at));
                            store(&mut dqi, at, dqv);
                        }
                        let (cd, td) = a.dist_cell;
                        scatter(gd, cd * d + c, (cd + 1) * d + c, td, grad);
                        for (m, &(cm, tm)) in a.cells.iter().enumerate() {
                            let gm = if MAX {
                                let mine =
                                    _mm256_cmp_ps::<_CMP_EQ_OQ>(win, _mm256_set1_ps(m as f32));
                                _mm256_and_ps(mine, grad)
                            } else {
                                _mm256_mul_ps(grad, scale)
                            };
                            scatter(ga, cm * d + c, (cm + 1) * d + c, tm, gm);
                        }
                    }
                }
            }
            let dq_i = &mut dq[(i - lo) * H * d..(i - lo + 1) * H * d];
            for h in 0..H {
                for c8 in 0..d / LANES {
                    let from = (c8 * H + h) * LANES;
                    dq_i[h * d + c8 * LANES..h * d + (c8 + 1) * LANES]
                        .copy_from_slice(&dqi[from..from + LANES]);
                }
            }
        }
    }

    /// `x[lo..lo + 8] += (1 - t) v`, then `x[hi..hi + 8] += t v` (one multiply-add each).
    ///
    /// # Safety
    /// `lo + 8 <= x.len()` and `hi + 8 <= x.len()`.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn scatter(x: &mut [f32], lo: usize, hi: usize, t: f32, v: __m256) {
        // SAFETY: the caller's bounds.
        unsafe {
            let a = _mm256_fmadd_ps(_mm256_set1_ps(1.0 - t), v, load(x, lo));
            store(x, lo, a);
            let b = _mm256_fmadd_ps(_mm256_set1_ps(t), v, load(x, hi));
            store(x, hi, b);
        }
    }

    /// Stores `v` into `x[c..c + 8]`.
    ///
    /// # Safety
    /// `c + 8 <= x.len()` (checked in debug builds).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn store(x: &mut [f32], c: usize, v: __m256) {
        debug_assert!(c + LANES <= x.len());
        // SAFETY: the caller guarantees `x[c..c + 8]` is in bounds; the store is unaligned.
        unsafe { _mm256_storeu_ps(x.as_mut_ptr().add(c), v) }
    }

    /// [`hsum`] of a vector's lanes.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn sum_lanes(a: __m256) -> f32 {
        let mut lanes = [0.0f32; LANES];
        // SAFETY: `lanes` holds 8 f32; the store is unaligned.
        unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), a) };
        hsum(lanes)
    }

    /// Channels `c..c + 8` of `x`.
    ///
    /// # Safety
    /// `c + 8 <= x.len()` (checked in debug builds).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn load(x: &[f32], c: usize) -> __m256 {
        debug_assert!(c + LANES <= x.len());
        // SAFETY: the caller guarantees `x[c..c + 8]` is in bounds; the load is unaligned.
        unsafe { _mm256_loadu_ps(x.as_ptr().add(c)) }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use crate::geometry::GeoIndices;

    /// Rows of every shape the kernels take: head counts the x86 path is built for and
    /// one it is not (3), both reductions, widths at, below and across the 8 lanes.
    fn cases() -> Vec<(GeoLookup, Vec<f32>, Blocks, Blocks, usize)> {
        let n = 7;
        let vals =
            |len: usize, s: f32| (0..len).map(|e| (e as f32 * s).sin()).collect::<Vec<f32>>();
        let mut out = Vec::new();
        for k in [2, 3, 5] {
            let geo = Arc::new(GeoIndices {
                n,
                k,
                rho: (0..n * n)
                    .map(|e| (e as f32 * 0.29).sin().abs() * 1.6)
                    .collect(),
                theta: (0..n * n * k)
                    .map(|e| (e as f32 * 0.83).cos().abs() * 2.2)
                    .collect(),
            });
            for reduction in [AngleReduction::Max, AngleReduction::Mean] {
                for heads in [1, 2, 3, 4, 8] {
                    for d in [5, 8, 21, 32] {
                        let lk = GeoLookup {
                            geo: geo.clone(),
                            step_d: 0.5,
                            step_a: 0.5,
                            reduction,
                        };
                        let bd = Blocks::new(&vals(5 * d, 0.37), d, 0.5);
                        let ba = Blocks::new(&vals(6 * d, 0.61), d, 0.5);
                        out.push((lk, vals(heads * n * d, 0.7), bd, ba, heads));
                    }
                }
            }
        }
        out
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// The backward's two paths, bit for bit, over all rows and over a row range.
    #[test]
    fn the_x86_and_portable_gradients_are_bit_identical() {
        for (lk, qt, bd, ba, heads) in cases() {
            let n = lk.geo.n;
            let g: Vec<f32> = (0..heads * n * n).map(|e| (e as f32 * 1.3).cos()).collect();
            for (lo, hi) in [(0, n), (2, 5)] {
                let run = |fast: bool| {
                    let d = bd.d;
                    let mut dq = vec![0.0; (hi - lo) * heads * d];
                    let (mut gd, mut ga) = (vec![0.0; bd.rows() * d], vec![0.0; ba.rows() * d]);
                    let out = GradOut {
                        dq: &mut dq,
                        table_d: &mut gd,
                        table_a: &mut ga,
                    };
                    match fast {
                        true => scores_grad_rows(&lk, &qt, &bd, &ba, &g, heads, (lo, hi), out),
                        false => portable_grad_rows(&lk, &qt, &bd, &ba, &g, heads, (lo, hi), out),
                    }
                    (dq, gd, ga)
                };
                let (fast, portable) = (run(true), run(false));
                let what = format!(
                    "{:?} k {} H {heads} d {} rows {lo}..{hi}",
                    lk.reduction, lk.geo.k, bd.d
                );
                assert_eq!(bits(&fast.0), bits(&portable.0), "dq, {what}");
                assert_eq!(bits(&fast.1), bits(&portable.1), "distance table, {what}");
                assert_eq!(bits(&fast.2), bits(&portable.2), "angle table, {what}");
            }
        }
    }

    #[test]
    fn the_x86_and_portable_rows_are_bit_identical() {
        for (lk, qt, bd, ba, heads) in cases() {
            for i in 0..lk.geo.n {
                let fast = scores_row(&lk, &qt, &bd, &ba, heads, i);
                let portable = portable_row(&lk, &qt, &bd, &ba, heads, i);
                assert_eq!(
                    bits(&fast),
                    bits(&portable),
                    "{:?} H {heads} d {} row {i}",
                    lk.reduction,
                    bd.d
                );
            }
        }
    }

    #[test]
    fn the_fused_row_equals_the_unfused_reference_to_rounding() {
        for (lk, qt, bd, ba, heads) in cases() {
            for i in 0..lk.geo.n {
                let fast = scores_row(&lk, &qt, &bd, &ba, heads, i);
                let reference =
                    crate::lookup_op::scores_row_reference(&lk, &qt, &bd, &ba, heads, i);
                for (a, b) in fast.iter().zip(&reference) {
                    assert!((a - b).abs() <= 1e-5 * (1.0 + b.abs()), "{a} vs {b}");
                }
            }
        }
    }
}
