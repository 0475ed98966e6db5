//! Exact nearest neighbours between two descriptor sets, both directions from one
//! brute-force pass over the distance matrix. Measured on the real 3DMatch pair at 5 cm
//! (4,144 x 5,105 descriptors) this is several times faster than a 33-d kiddo kd-tree (see
//! the crate bench).
//!
//! The distance is defined by [`exact_distance`]: `sum_k (s_k - t_k)^2` summed in `k` order
//! without FMA, and ties go to the lower index, so results are identical on any machine and
//! thread count. Two ways to get there:
//!
//! - portable ([`scan_body`], AVX2 without FMA where the CPU has it): that sum for every
//!   pair, register-blocked: three operations per pair and channel;
//! - x86 with AVX2 + FMA ([`dot`]): `|s|^2 + |t|^2 - 2 s.t`, one FMA per pair and channel,
//!   is within `DOT_BOUND * (|s|^2 + |t|^2)` of the exact distance (histograms are
//!   non-negative, so `s.t` has no cancellation; the bound's derivation is at
//!   [`DOT_BOUND`]). A pair whose lower bound is above some pair's upper bound cannot be
//!   the nearest; the few that remain get [`exact_distance`]. So the result is the
//!   portable path's, bit for bit (test `the_dot_path_gives_the_bits_of_the_exact_scan`).

use rayon::prelude::*;

use crate::histogram::FPFH_BINS;

type Desc = [f32; FPFH_BINS];
const LANES: usize = 8;
const ROWS: usize = 4;
/// Eight target descriptors, transposed: `[33][8]`.
type Block = [[f32; LANES]; FPFH_BINS];
/// Padding lanes: far from any histogram (values <= 200), still finite when squared.
const PAD: f32 = 1e15;

/// `(squared distance, index)`; `u32::MAX` = none.
pub(crate) type Best = (f32, u32);
pub(crate) const NONE: Best = (f32::INFINITY, u32::MAX);

#[inline(always)]
pub(crate) fn better(a: Best, b: Best) -> bool {
    a.0 < b.0 || (a.0 == b.0 && a.1 < b.1)
}

fn pack(t: &[Desc]) -> Vec<Block> {
    t.chunks(LANES)
        .map(|c| {
            let mut b = [[PAD; LANES]; FPFH_BINS];
            for (l, d) in c.iter().enumerate() {
                for k in 0..FPFH_BINS {
                    b[k][l] = d[k];
                }
            }
            b
        })
        .collect()
}

/// Rows `lo..hi` of `s` against all of `blocks`: per-row best target, and per-target
/// best row within this range. Running minima are kept per lane so that the updates
/// vectorise too (strict `<` while indices grow keeps the lowest index on ties).
#[inline(always)]
#[allow(clippy::needless_range_loop)] // index loops over fixed-size lanes vectorise as written
fn scan_body(
    s: &[Desc],
    lo: usize,
    hi: usize,
    blocks: &[Block],
    m_t: usize,
) -> (Vec<Best>, Vec<Best>) {
    let mut row_best = Vec::with_capacity(hi - lo);
    let mut col_d = vec![[f32::INFINITY; LANES]; blocks.len()];
    let mut col_i = vec![[u32::MAX; LANES]; blocks.len()];
    let mut i = lo;
    while i < hi {
        let valid = ROWS.min(hi - i);
        let q: [&Desc; ROWS] = std::array::from_fn(|r| &s[(i + r).min(hi - 1)]);
        let mut rd = [[f32::INFINITY; LANES]; ROWS];
        let mut rj = [[0u32; LANES]; ROWS];
        for (bi, b) in blocks.iter().enumerate() {
            let mut acc = [[0f32; LANES]; ROWS];
            for k in 0..FPFH_BINS {
                let t = &b[k];
                for r in 0..ROWS {
                    let x = q[r][k];
                    for l in 0..LANES {
                        let d = x - t[l];
                        acc[r][l] += d * d;
                    }
                }
            }
            for r in 0..ROWS {
                for l in 0..LANES {
                    let lt = acc[r][l] < rd[r][l];
                    rd[r][l] = if lt { acc[r][l] } else { rd[r][l] };
                    rj[r][l] = if lt { bi as u32 } else { rj[r][l] };
                }
            }
            let (cd, ci) = (&mut col_d[bi], &mut col_i[bi]);
            for r in 0..valid {
                for l in 0..LANES {
                    let lt = acc[r][l] < cd[l];
                    cd[l] = if lt { acc[r][l] } else { cd[l] };
                    ci[l] = if lt { (i + r) as u32 } else { ci[l] };
                }
            }
        }
        for r in 0..valid {
            let mut best = NONE;
            for l in 0..LANES {
                let j = rj[r][l] as usize * LANES + l;
                if j < m_t && better((rd[r][l], j as u32), best) {
                    best = (rd[r][l], j as u32);
                }
            }
            row_best.push(best);
        }
        i += ROWS;
    }
    let col_best = (0..m_t)
        .map(|j| (col_d[j / LANES][j % LANES], col_i[j / LANES][j % LANES]))
        .collect();
    (row_best, col_best)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn scan_avx2(
    s: &[Desc],
    lo: usize,
    hi: usize,
    blocks: &[Block],
    m_t: usize,
) -> (Vec<Best>, Vec<Best>) {
    scan_body(s, lo, hi, blocks, m_t)
}

fn scan(s: &[Desc], lo: usize, hi: usize, blocks: &[Block], m_t: usize) -> (Vec<Best>, Vec<Best>) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        return unsafe { scan_avx2(s, lo, hi, blocks, m_t) };
    }
    scan_body(s, lo, hi, blocks, m_t)
}

/// For every `s[i]` its nearest `t[j]`, and for every `t[j]` its nearest `s[i]`
/// (squared Euclidean, ties to the lower index).
///
/// # Shapes
/// `s`: `[m_s, 33]`, `t`: `[m_t, 33]` -> (`[m_s]`, `[m_t]`).
pub(crate) fn nearest_both_ways(s: &[Desc], t: &[Desc]) -> (Vec<Best>, Vec<Best>) {
    // The dot path's error bound holds for finite non-negative descriptors (histograms);
    // anything else takes the exact scan.
    #[cfg(target_arch = "x86_64")]
    {
        let histograms = |x: &[Desc]| x.iter().flatten().all(|&v| (0.0..=1e6).contains(&v));
        if std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
            && histograms(s)
            && histograms(t)
        {
            return dot::nearest_both_ways(s, t);
        }
    }
    exact_both_ways(s, t)
}

/// Rows per parallel task: about four tasks per thread, whole row groups.
fn chunk_rows(m_s: usize) -> usize {
    m_s.div_ceil(4 * rayon::current_num_threads())
        .next_multiple_of(ROWS)
        .max(4 * ROWS)
}

/// [`nearest_both_ways`] by the exact distance of every pair (the portable path).
pub(crate) fn exact_both_ways(s: &[Desc], t: &[Desc]) -> (Vec<Best>, Vec<Best>) {
    let (m_s, m_t) = (s.len(), t.len());
    if m_s == 0 || m_t == 0 {
        return (vec![NONE; m_s], vec![NONE; m_t]);
    }
    let blocks = pack(t);
    let chunk = chunk_rows(m_s);
    let parts: Vec<(Vec<Best>, Vec<Best>)> = (0..m_s.div_ceil(chunk))
        .into_par_iter()
        .map(|c| scan(s, c * chunk, ((c + 1) * chunk).min(m_s), &blocks, m_t))
        .collect();
    let mut row_best = Vec::with_capacity(m_s);
    let mut col_best = vec![NONE; m_t];
    for (rows, cols) in parts {
        row_best.extend(rows);
        for (acc, c) in col_best.iter_mut().zip(cols) {
            if better(c, *acc) {
                *acc = c;
            }
        }
    }
    (row_best, col_best)
}

/// The squared distance every path returns: `sum_k (s_k - t_k)^2`, summed in `k` order, each
/// square and sum rounded on its own (no FMA), as every lane of [`scan_body`] computes it.
#[inline]
pub(crate) fn exact_distance(s: &Desc, t: &Desc) -> f32 {
    let mut acc = 0f32;
    for k in 0..FPFH_BINS {
        let d = s[k] - t[k];
        acc += d * d;
    }
    acc
}

/// `|a - e| <= DOT_BOUND * (|s|^2 + |t|^2)` for `a` the dot path's `|s|^2 + |t|^2 - 2 s.t`
/// and `e` = [`exact_distance`], for non-negative descriptors (histograms). With `u = 2^-24`
/// and `g_n = n u / (1 - n u)`: the norms (sums of 33 squares) are within `g_34` of theirs,
/// the FMA chain of `s.t` within `g_33 s.t`, and the sum and the fused `- 2 s.t` add two
/// roundings, so `|a - D| <= g_36 (|s|^2 + |t|^2 + 2 s.t) <= 2 g_36 (|s|^2 + |t|^2)` for `D`
/// the true distance (`2 s.t <= |s|^2 + |t|^2`); `e` is within `g_36 D <= g_36 (|s|^2 +
/// |t|^2)` of `D`. In all `3 g_36 ~ 6.5e-6`; three times that is used.
const DOT_BOUND: f32 = 2e-5;

/// The dot-product path of [`nearest_both_ways`] (x86, AVX2 + FMA).
#[cfg(target_arch = "x86_64")]
mod dot {
    use std::arch::x86_64::*;

    use rayon::prelude::*;

    use super::{
        better, chunk_rows, exact_distance, pack, Best, Block, Desc, DOT_BOUND, LANES, NONE, ROWS,
    };
    use crate::histogram::FPFH_BINS;

    /// A pair that may be the nearest: `(row or column it is kept for, the other index,
    /// lower bound of its distance)`.
    type Candidate = (u32, u32, f32);

    /// What one range of rows leaves: every row's nearest column (final), and for the
    /// columns the running upper bound of their nearest row's distance (per column) and
    /// the candidates met on the way.
    struct Part {
        rows: Vec<Best>,
        col_upper: Vec<[f32; LANES]>,
        col_candidates: Vec<Candidate>,
    }

    fn norms(x: &[Desc]) -> Vec<f32> {
        x.iter()
            .map(|d| d.iter().fold(0f32, |a, &v| a + v * v))
            .collect()
    }

    /// Takes candidate `index` into `best` (by its exact `distance`, ties to the lower
    /// index) if its lower bound is at most `upper`, the least upper bound of its row or
    /// column; one above it cannot be the nearest.
    fn resolve(
        best: &mut Best,
        upper: f32,
        lower: f32,
        index: u32,
        distance: impl FnOnce() -> f32,
    ) {
        if lower <= upper {
            let e = (distance(), index);
            if better(e, *best) {
                *best = e;
            }
        }
    }

    pub(super) fn nearest_both_ways(s: &[Desc], t: &[Desc]) -> (Vec<Best>, Vec<Best>) {
        let (m_s, m_t) = (s.len(), t.len());
        if m_s == 0 || m_t == 0 {
            return (vec![NONE; m_s], vec![NONE; m_t]);
        }
        let blocks = pack(t);
        let (ns, mut nt) = (norms(s), norms(t));
        // Padding lanes: the padded descriptors' norm, so that their bounds stay huge.
        nt.resize(
            blocks.len() * LANES,
            FPFH_BINS as f32 * super::PAD * super::PAD,
        );
        let chunk = chunk_rows(m_s);
        let parts: Vec<Part> = (0..m_s.div_ceil(chunk))
            .into_par_iter()
            .map(|c| {
                let (lo, hi) = (c * chunk, ((c + 1) * chunk).min(m_s));
                // SAFETY: this path is only taken when the CPU has AVX2 and FMA
                // (`nearest_both_ways` checks both).
                unsafe { scan(s, t, &ns, &nt, (lo, hi), &blocks) }
            })
            .collect();
        // Columns: the final upper bound of each, then its surviving candidates.
        let mut upper = vec![f32::INFINITY; m_t];
        for p in &parts {
            for (j, u) in upper.iter_mut().enumerate() {
                *u = u.min(p.col_upper[j / LANES][j % LANES]);
            }
        }
        let mut col_best = vec![NONE; m_t];
        let mut rows = Vec::with_capacity(m_s);
        for p in parts {
            for &(j, i, lower) in &p.col_candidates {
                let (i, j) = (i as usize, j as usize);
                resolve(&mut col_best[j], upper[j], lower, i as u32, || {
                    exact_distance(&s[i], &t[j])
                });
            }
            rows.extend(p.rows);
        }
        (rows, col_best)
    }

    /// Rows `lo..hi` against every column, four rows at a time.
    ///
    /// Rows: every pair's lower bound goes to a buffer while the row's upper bounds are
    /// reduced; after the last column the pairs whose lower bound is not above the row's
    /// least upper bound are the candidates. Columns: a running minimum of the upper
    /// bounds per column; a pair whose lower bound is not above the running minimum before
    /// it is kept (one above it is above the final minimum too, so it cannot be the
    /// nearest). The check is made once per four rows and block, against their least lower
    /// bound, so that the rare hits cost a branch per group.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    unsafe fn scan(
        s: &[Desc],
        t: &[Desc],
        ns: &[f32],
        nt: &[f32],
        (lo, hi): (usize, usize),
        blocks: &[Block],
    ) -> Part {
        let m_t = t.len();
        let nb = blocks.len();
        let mut col_upper = vec![[f32::INFINITY; LANES]; nb];
        let mut col_candidates: Vec<Candidate> = Vec::new();
        let mut rows = vec![NONE; hi - lo];
        // The lower bounds of the current four rows, `[ROWS][nb * 8]`.
        let mut lower_buf = vec![0f32; ROWS * nb * LANES];
        let bound = _mm256_set1_ps(DOT_BOUND);
        let two = _mm256_set1_ps(2.0);
        let inf = _mm256_set1_ps(f32::INFINITY);
        let mut i = lo;
        while i < hi {
            let valid = ROWS.min(hi - i);
            let q: [&Desc; ROWS] = std::array::from_fn(|r| &s[(i + r).min(hi - 1)]);
            let nq: [__m256; ROWS] =
                std::array::from_fn(|r| _mm256_set1_ps(ns[(i + r).min(hi - 1)]));
            // Rows past `valid` (the last group) repeat the last row; they neither update
            // the columns' minima nor become candidates.
            let off: [__m256; ROWS] =
                std::array::from_fn(|r| if r < valid { _mm256_setzero_ps() } else { inf });
            let mut ru = [inf; ROWS];
            let mut bi = 0;
            while bi < nb {
                let pair = bi + 1 < nb;
                let mut acc = [[_mm256_setzero_ps(); 2]; ROWS];
                for k in 0..FPFH_BINS {
                    // SAFETY: `bi < nb` and `bi + 1` is used only when `< nb` (else the
                    // same block twice); each block row holds 8 f32.
                    let (t0, t1) = unsafe {
                        (
                            _mm256_loadu_ps(blocks[bi][k].as_ptr()),
                            _mm256_loadu_ps(blocks[if pair { bi + 1 } else { bi }][k].as_ptr()),
                        )
                    };
                    for r in 0..ROWS {
                        let x = _mm256_set1_ps(q[r][k]);
                        acc[r][0] = _mm256_fmadd_ps(x, t0, acc[r][0]);
                        acc[r][1] = _mm256_fmadd_ps(x, t1, acc[r][1]);
                    }
                }
                // Index loops over the fixed-size tile: `h` picks a column of `acc` rows.
                #[allow(clippy::needless_range_loop)]
                for h in 0..1 + pair as usize {
                    let b = bi + h;
                    // SAFETY: `nt` holds `nb * 8` norms (padded); `b < nb`.
                    let ntv = unsafe { _mm256_loadu_ps(nt.as_ptr().add(b * LANES)) };
                    let mut lower = [inf; ROWS];
                    let mut upper = [inf; ROWS];
                    for r in 0..ROWS {
                        let sum = _mm256_add_ps(nq[r], ntv);
                        let a = _mm256_fnmadd_ps(two, acc[r][h], sum);
                        let slack = _mm256_mul_ps(bound, sum);
                        lower[r] = _mm256_add_ps(_mm256_sub_ps(a, slack), off[r]);
                        upper[r] = _mm256_add_ps(_mm256_add_ps(a, slack), off[r]);
                        ru[r] = _mm256_min_ps(ru[r], upper[r]);
                        // SAFETY: `lower_buf` holds `ROWS * nb * 8`; this is row `r`'s
                        // block `b`.
                        unsafe {
                            _mm256_storeu_ps(
                                lower_buf.as_mut_ptr().add((r * nb + b) * LANES),
                                lower[r],
                            )
                        };
                    }
                    // SAFETY: `b < nb`, and `col_upper` has `nb` rows of 8.
                    let cu = unsafe { _mm256_loadu_ps(col_upper[b].as_ptr()) };
                    let least = lower.iter().fold(inf, |a, &x| _mm256_min_ps(a, x));
                    if _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(least, cu)) != 0 {
                        // Rows in order, each against the minimum before it.
                        let mut run = cu;
                        for r in 0..valid {
                            let hit =
                                _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(lower[r], run));
                            run = _mm256_min_ps(run, upper[r]);
                            if hit != 0 {
                                let mut low = [0f32; LANES];
                                // SAFETY: `low` holds 8 f32.
                                unsafe { _mm256_storeu_ps(low.as_mut_ptr(), lower[r]) };
                                for (l, &x) in low.iter().enumerate() {
                                    let j = b * LANES + l;
                                    if hit >> l & 1 == 1 && j < m_t {
                                        col_candidates.push((j as u32, (i + r) as u32, x));
                                    }
                                }
                            }
                        }
                    }
                    let group = upper.iter().fold(inf, |a, &x| _mm256_min_ps(a, x));
                    // SAFETY: as the load above.
                    unsafe {
                        _mm256_storeu_ps(col_upper[b].as_mut_ptr(), _mm256_min_ps(cu, group))
                    };
                }
                bi += 1 + pair as usize;
            }
            // Rows: the least upper bound, then the pairs whose lower bound is not above it.
            for r in 0..valid {
                let mut lanes = [0f32; LANES];
                // SAFETY: `lanes` holds 8 f32.
                unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), ru[r]) };
                let least = lanes.iter().fold(f32::INFINITY, |a, &x| a.min(x));
                let uv = _mm256_set1_ps(least);
                let row = i + r;
                let buf = &lower_buf[r * nb * LANES..(r + 1) * nb * LANES];
                for b in 0..nb {
                    // SAFETY: `buf` holds `nb * 8`.
                    let lv = unsafe { _mm256_loadu_ps(buf.as_ptr().add(b * LANES)) };
                    let hit = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(lv, uv));
                    if hit != 0 {
                        for l in 0..LANES {
                            let j = b * LANES + l;
                            if hit >> l & 1 == 1 && j < m_t {
                                resolve(&mut rows[row - lo], least, buf[j], j as u32, || {
                                    exact_distance(&s[row], &t[j])
                                });
                            }
                        }
                    }
                }
            }
            i += ROWS;
        }
        Part {
            rows,
            col_upper,
            col_candidates,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(q: &Desc, t: &[Desc]) -> Best {
        let mut best = NONE;
        for (j, d) in t.iter().enumerate() {
            let e: f32 = (0..FPFH_BINS).fold(0.0, |a, k| a + (q[k] - d[k]) * (q[k] - d[k]));
            if better((e, j as u32), best) {
                best = (e, j as u32);
            }
        }
        best
    }

    #[test]
    fn matches_a_plain_scan_both_ways_with_ragged_sizes() {
        let gen = |n: usize, seed: usize| -> Vec<Desc> {
            (0..n)
                .map(|i| {
                    std::array::from_fn(|k| {
                        (((i * 31 + k * 17 + seed) * 2654435761) % 1000) as f32 / 5.0
                    })
                })
                .collect()
        };
        let (s, t) = (gen(37, 1), gen(21, 2));
        let (rb, cb) = nearest_both_ways(&s, &t);
        for (i, q) in s.iter().enumerate() {
            assert_eq!(rb[i], brute(q, &t));
        }
        for (j, q) in t.iter().enumerate() {
            assert_eq!(cb[j], brute(q, &s));
        }
        // Exact duplicates: ties go to the lowest index.
        let dup = vec![[1.0; FPFH_BINS]; 5];
        for f in [nearest_both_ways, exact_both_ways] {
            let (rb, cb) = f(&dup, &dup);
            assert!(rb.iter().chain(&cb).all(|&(d, j)| d == 0.0 && j == 0));
            assert_eq!(f(&[], &t).1, vec![NONE; 21]);
        }
        let (rb, cb) = exact_both_ways(&s, &t);
        for (i, q) in s.iter().enumerate() {
            assert_eq!(rb[i], brute(q, &t));
            assert_eq!(rb[i].0, exact_distance(q, &t[rb[i].1 as usize]));
        }
        for (j, q) in t.iter().enumerate() {
            assert_eq!(cb[j], brute(q, &s));
        }
    }

    /// FPFH-like histograms: three blocks of 11 bins summing to 200, drawn from a few
    /// prototypes plus small noise (so many near ties), some exact duplicates, and a few
    /// rows that differ from another in one bin by one ulp.
    fn histograms(n: usize, seed: u64) -> Vec<Desc> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let protos: Vec<Desc> = (0..6)
            .map(|_| std::array::from_fn(|_| rng.random_range(0.0f32..1.0).powi(3)))
            .collect();
        let mut out: Vec<Desc> = Vec::with_capacity(n);
        for i in 0..n {
            let mut d: Desc = match i % 7 {
                0 if i > 0 => out[rng.random_range(0..i)],
                1 if i > 0 => {
                    let mut d = out[rng.random_range(0..i)];
                    let k = rng.random_range(0..FPFH_BINS);
                    d[k] = f32::from_bits(d[k].to_bits() + 1);
                    d
                }
                _ => {
                    let p = &protos[rng.random_range(0..protos.len())];
                    std::array::from_fn(|k| p[k] + 0.02 * rng.random_range(0.0f32..1.0))
                }
            };
            if i % 7 > 1 {
                for b in 0..3 {
                    let block = &mut d[11 * b..11 * (b + 1)];
                    let sum: f32 = block.iter().sum();
                    block.iter_mut().for_each(|x| *x *= 200.0 / sum);
                }
            }
            out.push(d);
        }
        out
    }

    #[test]
    fn the_dot_path_gives_the_bits_of_the_exact_scan() {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            let mut compared = 0;
            for (m_s, m_t, seed) in [
                (1, 1, 1),
                (3, 17, 2),
                (37, 21, 3),
                (250, 301, 4),
                (1203, 997, 5),
            ] {
                let (s, t) = (histograms(m_s, seed), histograms(m_t, seed + 100));
                for (a, b) in [(&s, &t), (&t, &s), (&s, &s)] {
                    assert_eq!(
                        dot::nearest_both_ways(a, b),
                        exact_both_ways(a, b),
                        "{m_s} x {m_t}"
                    );
                    compared += 1;
                }
            }
            // On several thread counts (the row ranges differ).
            let (s, t) = (histograms(700, 9), histograms(800, 10));
            let reference = exact_both_ways(&s, &t);
            for threads in [1, 3] {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                assert_eq!(pool.install(|| dot::nearest_both_ways(&s, &t)), reference);
            }
            assert_eq!(compared, 15);
        }
    }
}
