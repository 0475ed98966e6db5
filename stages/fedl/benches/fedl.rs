//! FEDL forward on realistic sizes: 300 superpoints per cloud, random weights,
//! for the 3dmatch (d = 256) and small (d = 128) widths, tabulated embedding.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use criterion::{criterion_group, criterion_main, Criterion};
use d3former_fedl::{
    geo_indices, Fedl, FedlConfig, FedlInput, GeoEmbedding, GeoScores, TableSteps,
};

fn cloud(n: usize, seed: f32) -> Vec<[f32; 3]> {
    (0..n)
        .map(|i| {
            let t = i as f32 + seed;
            [
                (t * 0.37).sin() * 2.0,
                (t * 0.91).cos() * 1.5,
                (t * 0.13).sin(),
            ]
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let dev = Device::Cpu;
    let n = 300;
    for (name, cfg) in [
        ("3dmatch", FedlConfig::default()),
        (
            "small",
            FedlConfig {
                input_dim: 256,
                hidden_dim: 128,
                output_dim: 128,
                ..FedlConfig::default()
            },
        ),
    ] {
        let vm = VarMap::new();
        let fedl = Fedl::new(VarBuilder::from_varmap(&vm, DType::F32, &dev), &cfg).unwrap();
        let (ps, pt) = (cloud(n, 0.0), cloud(n, 0.5));
        let fs = Tensor::randn(0f32, 1.0, (n, cfg.input_dim), &dev).unwrap();
        let ft = Tensor::randn(0f32, 1.0, (n, cfg.input_dim), &dev).unwrap();
        let sal: Vec<bool> = (0..n).map(|i| i % 3 == 0).collect();
        c.bench_function(&format!("fedl_forward_{name}_n300"), |b| {
            b.iter(|| {
                fedl.forward(
                    FedlInput {
                        points: &ps,
                        feats: &fs,
                        salient: &sal,
                    },
                    FedlInput {
                        points: &pt,
                        feats: &ft,
                        salient: &sal,
                    },
                )
                .unwrap()
            })
        });
        let emb = GeoEmbedding::new(
            VarBuilder::from_varmap(&vm, DType::F32, &dev).pp("e"),
            cfg.hidden_dim,
            cfg.reduction_a,
        )
        .unwrap();
        c.bench_function(&format!("geo_indices_and_tables_{name}_n300"), |b| {
            b.iter(|| {
                let g = geo_indices(&ps, cfg.sigma_d, cfg.sigma_a_deg, cfg.angle_k);
                let steps = TableSteps {
                    tolerance: cfg.table_tolerance,
                    ..TableSteps::INFERENCE
                };
                emb.lookup_tables(&g, 12.0, steps).unwrap()
            })
        });
        // The position-score kernel alone (one cloud, one layer): forward as inference
        // runs it, and forward + backward as training does.
        let g = geo_indices(&cloud(400, 0.0), cfg.sigma_d, cfg.sigma_a_deg, cfg.angle_k);
        let steps = TableSteps {
            tolerance: cfg.table_tolerance,
            ..TableSteps::INFERENCE
        };
        let lt = emb.lookup_tables(&g, 12.0, steps).unwrap();
        let (heads, d) = (cfg.num_heads, cfg.hidden_dim);
        let qt = candle_core::Var::randn(0f32, 1.0, (heads, 400, d), &dev).unwrap();
        let op = GeoScores(lt.op.clone());
        c.bench_function(&format!("geo_scores_{name}_n400"), |b| {
            b.iter(|| {
                qt.as_tensor()
                    .apply_op3_no_bwd(&lt.dist, &lt.angle, &op)
                    .unwrap()
            })
        });
        let w = Tensor::randn(0f32, 1.0, (heads, 400, 400), &dev).unwrap();
        c.bench_function(&format!("geo_scores_backward_{name}_n400"), |b| {
            b.iter(|| {
                let s = qt
                    .as_tensor()
                    .apply_op3(&lt.dist, &lt.angle, op.clone())
                    .unwrap();
                (s * &w).unwrap().sum_all().unwrap().backward().unwrap()
            })
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10).measurement_time(std::time::Duration::from_secs(5));
    targets = bench
}
criterion_main!(benches);
