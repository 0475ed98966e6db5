//! Exact nearest neighbours between two descriptor sets, both directions from one
//! brute-force pass over the distance matrix (register-blocked, AVX2 when the CPU has
//! it). Measured on the real 3DMatch pair at 5 cm (4,144 x 5,105 descriptors) this is
//! several times faster than a 33-d kiddo kd-tree (see the crate bench).
//!
//! Every squared distance is summed in the same order whatever the vector width or
//! thread count (no FMA), and ties go to the lower index, so results are identical
//! on any machine and thread count.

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
    let (m_s, m_t) = (s.len(), t.len());
    if m_s == 0 || m_t == 0 {
        return (vec![NONE; m_s], vec![NONE; m_t]);
    }
    let blocks = pack(t);
    let chunk = m_s
        .div_ceil(4 * rayon::current_num_threads())
        .next_multiple_of(ROWS)
        .max(4 * ROWS);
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
        let (rb, cb) = nearest_both_ways(&dup, &dup);
        assert!(rb.iter().chain(&cb).all(|&(d, j)| d == 0.0 && j == 0));
        assert_eq!(nearest_both_ways(&[], &t).1, vec![NONE; 21]);
    }
}
