//! Floating-point operation counts of one backbone forward (multiply-add = 2 FLOPs),
//! for GFLOP/s reports: KPConv correlation + kernel weights, Linear layers.
//! Normalisation, activations, gathers and pooling are not counted.

use crate::config::BackboneConfig;
use crate::pyramid_tensors::PyramidTensors;

/// KPConv on `m` queries with `h` neighbour slots: `2 m h K c_in` (correlation) +
/// `2 m K c_in c_out` (kernel weights).
pub fn kpconv_flops(m: usize, h: usize, kernel_size: usize, c_in: usize, c_out: usize) -> u64 {
    2 * (m * h * kernel_size * c_in) as u64 + 2 * (m * kernel_size * c_in * c_out) as u64
}

fn residual_flops(
    n_support: usize,
    m: usize,
    h: usize,
    k: usize,
    c_in: usize,
    c_out: usize,
) -> u64 {
    let mid = c_out / 4;
    let mut f = kpconv_flops(m, h, k, mid, mid) + 2 * (m * mid * c_out) as u64;
    if c_in != mid {
        f += 2 * (n_support * c_in * mid) as u64;
    }
    if c_in != c_out {
        f += 2 * (m * c_in * c_out) as u64;
    }
    f
}

/// FLOPs of `KpConvFpn::forward` with `cfg` on `pyr` (same for both KPConv paths).
pub fn backbone_flops(cfg: &BackboneConfig, pyr: &PyramidTensors) -> u64 {
    let (encoders, decoder) = block_flops(cfg, pyr);
    encoders.iter().flatten().sum::<u64>() + decoder
}

/// FLOPs of every encoder block, `[level][block]` in the order the forward runs them
/// (`encoder{level+1}_{block+1}`), and of the whole decoder.
pub fn block_flops(cfg: &BackboneConfig, pyr: &PyramidTensors) -> (Vec<Vec<u64>>, u64) {
    let k = cfg.kernel_size;
    let n = |l: usize| pyr.levels[l].points.len();
    let h = |l: usize| pyr.levels[l].neighbors.k();
    let mut encoders = vec![vec![
        kpconv_flops(n(0), h(0), k, cfg.input_dim, cfg.init_dim),
        residual_flops(n(0), n(0), h(0), k, cfg.init_dim, cfg.level_dim(0)),
    ]];
    for l in 1..pyr.num_levels() {
        let (prev, w) = (cfg.level_dim(l - 1), cfg.level_dim(l));
        encoders.push(vec![
            residual_flops(n(l - 1), n(l), pyr.subsampling[l - 1].k(), k, prev, prev),
            residual_flops(n(l), n(l), h(l), k, prev, w),
            residual_flops(n(l), n(l), h(l), k, w, w),
        ]);
    }
    let s = pyr.num_levels();
    let mut latent = cfg.level_dim(s - 1);
    let mut decoder = 0;
    for l in (cfg.dense_level..s - 1).rev() {
        let w = cfg.level_dim(l);
        let out = if l == cfg.dense_level {
            cfg.output_dim
        } else {
            w
        };
        decoder += 2 * (n(l) * (latent + w) * out) as u64;
        latent = w;
    }
    (encoders, decoder)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kpconv_count_by_hand() {
        // 10 queries, 4 slots, 15 kernel points, 2 -> 3 channels.
        assert_eq!(
            kpconv_flops(10, 4, 15, 2, 3),
            2 * 10 * 4 * 15 * 2 + 2 * 10 * 15 * 2 * 3
        );
    }
}
