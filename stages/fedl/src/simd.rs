//! The CPU kernels' shared pieces: AVX2 dispatch with a bit-identical baseline, an
//! 8-lane dot product, and the head-major layout of per-row score blocks.

pub(crate) const LANES: usize = 8;

/// Per-row `[H, n]` score blocks -> one `[H, n, n]` row-major buffer.
pub(crate) fn heads_major(rows: &[Vec<f32>], heads: usize, n: usize) -> Vec<f32> {
    let mut scores = vec![0.0f32; heads * n * n];
    for (i, row) in rows.iter().enumerate() {
        for h in 0..heads {
            scores[(h * n + i) * n..(h * n + i + 1) * n].copy_from_slice(&row[h * n..(h + 1) * n]);
        }
    }
    scores
}

/// `fn $name(args) -> R` that runs `$imp(args)` compiled for AVX2 when the CPU has
/// it, else the baseline build. `$imp` must be `#[inline(always)]` so its whole
/// body is compiled with the feature; the kernels use no fused multiply-add and
/// fixed 8-lane accumulators, so both builds give bit-identical results.
#[macro_export]
#[doc(hidden)]
macro_rules! avx2_dispatch {
    ($(#[$m:meta])* fn $name:ident => $imp:ident ( $($a:ident : $t:ty),* $(,)? ) -> $r:ty) => {
        $(#[$m])*
        #[allow(clippy::too_many_arguments)]
        fn $name($($a: $t),*) -> $r {
            #[cfg(target_arch = "x86_64")]
            {
                #[allow(clippy::too_many_arguments)]
                #[target_feature(enable = "avx2")]
                unsafe fn avx2($($a: $t),*) -> $r {
                    $imp($($a),*)
                }
                if std::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU supports AVX2 (checked just above).
                    return unsafe { avx2($($a),*) };
                }
            }
            $imp($($a),*)
        }
    };
}

/// `a . b` with 8 lane accumulators summed in order at the end.
#[cfg(test)]
#[inline(always)]
pub(crate) fn dot8(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..LANES {
            acc[l] += x[l] * y[l];
        }
    }
    for (l, (x, y)) in ra.iter().zip(rb).enumerate() {
        acc[l] += x * y;
    }
    acc.iter().sum()
}
