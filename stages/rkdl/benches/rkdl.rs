//! RKDL kernels on realistic sizes: the fused Sinkhorn over 256 patch pairs of
//! 64 x 64 (3dmatch) and 128 x 128 (kitti), 100 iterations.

use criterion::{criterion_group, criterion_main, Criterion};
use d3former_rkdl::{log_optimal_transport_batch, OtProblem};

fn bench(c: &mut Criterion) {
    for k in [64usize, 128] {
        let scores: Vec<Vec<f32>> = (0..256)
            .map(|b| {
                (0..k * k)
                    .map(|e| (((e * 31 + b * 7) % 97) as f32 / 97.0 - 0.5) * 4.0)
                    .collect()
            })
            .collect();
        let mask: Vec<bool> = (0..k).map(|i| i < k * 7 / 8).collect();
        let problems: Vec<OtProblem<'_>> = scores
            .iter()
            .map(|s| OtProblem {
                scores: s,
                rows: k,
                cols: k,
                row_mask: &mask,
                col_mask: &mask,
            })
            .collect();
        c.bench_function(&format!("sinkhorn_256x{k}x{k}_100it"), |b| {
            b.iter(|| log_optimal_transport_batch(&problems, 1.0, 100))
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10).measurement_time(std::time::Duration::from_secs(5));
    targets = bench
}
criterion_main!(benches);
