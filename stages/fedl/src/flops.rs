//! Floating-point operation counts of FEDL's layers (multiply-add = 2 FLOPs), for
//! `d3former bench model`: the linear maps, the attention products and the geometric
//! position scores. Softmax, normalisation, the angle max and gathers are not counted.
//! `n` / `m`: query / memory rows, `d`: width, `heads`: H, `k`: angles per pair.

/// Linear map of `n` rows, `c_in -> c_out`.
pub fn linear(n: usize, c_in: usize, c_out: usize) -> u64 {
    2 * (n * c_in * c_out) as u64
}

/// The feed-forward `d -> 2d -> d`.
fn ffn(n: usize, d: usize) -> u64 {
    linear(n, d, 2 * d) + linear(n, 2 * d, d)
}

/// Content attention of `n` queries over `m` keys: `q k^T` and `a v`, all heads.
fn attention(n: usize, m: usize, d: usize) -> u64 {
    4 * (n * m * d) as u64
}

/// Position scores of one cloud ([`crate::lookup_op::GeoScores`]): per pair `k + 1`
/// interpolations and the sum (`2 (k + 2) d`) and one dot product per head (`2 H d`).
pub fn geo_scores(n: usize, d: usize, heads: usize, k: usize) -> u64 {
    (n * n) as u64 * 2 * ((k + 2) * d + heads * d) as u64
}

/// Geometric self-attention + FFN on `n` superpoints: q, k, v, `(W_P^h)^T q^h`, the
/// output linear, the FFN, the content attention and the position scores.
pub fn self_layer(n: usize, d: usize, heads: usize, k: usize) -> u64 {
    5 * linear(n, d, d) + ffn(n, d) + attention(n, n, d) + geo_scores(n, d, heads, k)
}

/// Cross attention of `n` queries over `m` + FFN.
pub fn cross_layer(n: usize, m: usize, d: usize) -> u64 {
    2 * linear(n, d, d) + 2 * linear(m, d, d) + ffn(n, d) + attention(n, m, d)
}

/// Saliency-guided intra attention: `n_ns` non-salient queries over `n_s` salient + MLP.
pub fn sal_layer(n_ns: usize, n_s: usize, d: usize) -> u64 {
    linear(n_ns, d, d) + 2 * linear(n_s, d, d) + ffn(n_ns, d) + attention(n_ns, n_s, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn self_layer_count_by_hand() {
        // n = 10, d = 8, H = 2, k = 3: 18 n d^2 + n^2 (4 d + 2 (k + 2) d + 2 H d).
        let (n, d, h, k) = (10u64, 8u64, 2usize, 3u64);
        let want = 18 * n * d * d + n * n * (4 * d + 2 * (k + 2) * d + 2 * h as u64 * d);
        assert_eq!(self_layer(10, 8, h, 3), want);
        // Cross, n = 10 over m = 6: 12 n d^2 + 4 m d^2 + 4 n m d.
        assert_eq!(
            cross_layer(10, 6, 8),
            12 * 10 * 64 + 4 * 6 * 64 + 4 * 10 * 6 * 8
        );
    }
}
