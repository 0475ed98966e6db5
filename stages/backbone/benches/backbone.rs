//! KPConv-FPN forward on a real 3DMatch fragment (redkitchen cloud_bin_0, 18,977
//! points) and the LiDAR pair: generic candle path vs fused kernel, a training step
//! (forward + backward of both clouds, toy loss), and candle's 1024^3 matmul as the
//! peak. The training-step throughput counts 3x the forward FLOPs.
//! Throughput is reported in FLOPs ("elem/s" = FLOP/s, see `flops.rs`).
//!
//! `cargo bench -p d3former-backbone --bench backbone`

use std::path::PathBuf;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use d3former_backbone::{
    backbone_flops, frozen_var_builder, seeded_var_builder, BackboneConfig, KpConvFpn, KpConvPath,
    PyramidTensors,
};
use d3former_common::geometry::build_pyramid;
use d3former_common::geometry::calibrate_neighbor_limits;

fn shared_data() -> PathBuf {
    let mut dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    loop {
        if dir.join("shared/data").is_dir() {
            return dir.join("shared/data");
        }
        if !dir.pop() {
            return PathBuf::from("../shared/data");
        }
    }
}

fn cloud(rel: &str) -> Vec<[f32; 3]> {
    d3former_common::io::read_cloud(shared_data().join(rel))
        .expect("shared test cloud")
        .points
}

/// Inference weights (detached: no backprop graph), as the binary loads them.
fn model(cfg: &BackboneConfig) -> KpConvFpn {
    let vb = frozen_var_builder(
        &VarMap::new(),
        0,
        Default::default(),
        DType::F32,
        &Device::Cpu,
    );
    KpConvFpn::new(vb.pp("backbone"), cfg).expect("model")
}

fn trainable(cfg: &BackboneConfig) -> (VarMap, KpConvFpn) {
    let map = VarMap::new();
    let vb = seeded_var_builder(&map, 0, Default::default(), DType::F32, &Device::Cpu);
    let m = KpConvFpn::new(vb.pp("backbone"), cfg).expect("model");
    (map, m)
}

fn pyramid(cfg: &BackboneConfig, pts: &[[f32; 3]]) -> PyramidTensors {
    PyramidTensors::new(
        &build_pyramid(pts, &cfg.pyramid).expect("pyramid"),
        &Device::Cpu,
    )
    .expect("tensors")
}

fn matmul_peak(c: &mut Criterion) {
    // The binary's allocator settings (this group runs first).
    d3former_common::alloc::tune_allocator();
    let a = Tensor::randn(0f32, 1., (1024, 1024), &Device::Cpu).expect("a");
    let b = Tensor::randn(0f32, 1., (1024, 1024), &Device::Cpu).expect("b");
    let mut g = c.benchmark_group("matmul");
    g.throughput(Throughput::Elements(2 * 1024 * 1024 * 1024));
    g.sample_size(20);
    g.bench_function("candle_1024^3", |x| x.iter(|| a.matmul(&b).expect("mm")));
    g.finish();
}

/// A named preset's backbone from its model config TOML in `configs/`.
fn preset(name: &str) -> BackboneConfig {
    let path = format!("{}/../../configs/{name}.toml", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap();
    BackboneConfig::from_model_toml(&text, &path).unwrap()
}

fn forward(c: &mut Criterion) {
    let target = cloud("real/3dmatch-redkitchen-0-6/target_cloud_bin_0.npy");
    let source = cloud("real/3dmatch-redkitchen-0-6/source_cloud_bin_6.npy");
    let lidar = cloud("real/lidar-urban-pair/target.pcd");
    let lidar_src = cloud("real/lidar-urban-pair/source.pcd");
    for (name, cfg, pts, pts2) in [
        ("3dmatch", BackboneConfig::default(), &target, &source),
        ("indoor-small", preset("indoor-small"), &target, &source),
        (
            "indoor-small-cyl",
            preset("indoor-small-cyl"),
            &target,
            &source,
        ),
        ("outdoor-small", preset("outdoor-small"), &lidar, &lidar_src),
    ] {
        let limits = calibrate_neighbor_limits(&[pts, pts2], &cfg.pyramid, 0.8).unwrap_or_default();
        let pyr = pyramid(&cfg, pts);
        let sizes: Vec<usize> = pyr.levels.iter().map(|l| l.points.len()).collect();
        let flops = backbone_flops(&cfg, &pyr);
        println!("{name}: levels {sizes:?}, limits {:?} (calibrated 0.8 on the pair: {limits:?}), {:.2} GFLOP", cfg.pyramid.neighbor_limits, flops as f64 / 1e9);
        let m = model(&cfg);
        let mut g = c.benchmark_group(format!("backbone_{name}"));
        g.throughput(Throughput::Elements(flops));
        g.sample_size(10);
        g.bench_function("forward_generic", |b| {
            b.iter(|| m.forward(&pyr).expect("fwd").dense_feats)
        });
        g.bench_function("forward_fused", |b| {
            b.iter(|| m.forward_inference(&pyr).expect("fwd").dense_feats)
        });
        if name != "3dmatch" {
            let pyr2 = pyramid(&cfg, pts2);
            let (_, tm) = trainable(&cfg);
            g.throughput(Throughput::Elements(
                3 * (flops + backbone_flops(&cfg, &pyr2)),
            ));
            for (label, path) in [
                ("train_step_pair_generic", KpConvPath::Generic),
                ("train_step_pair_fused", KpConvPath::Fused),
            ] {
                g.bench_function(label, |b| {
                    b.iter(|| {
                        let loss = |p: &PyramidTensors| -> candle_core::Result<Tensor> {
                            let o = tm
                                .forward_with(p, path)
                                .map_err(|e| candle_core::Error::Msg(e.to_string()))?;
                            o.dense_feats.sqr()?.mean_all()?
                                + o.superpoint_feats.sqr()?.mean_all()?
                        };
                        let l = (loss(&pyr).expect("a") + loss(&pyr2).expect("b")).expect("sum");
                        l.backward().expect("backward")
                    })
                });
            }
        }
        g.finish();
    }
}

fn ops(c: &mut Criterion) {
    use candle_nn::Module;
    let dev = Device::Cpu;
    let vb = frozen_var_builder(&VarMap::new(), 0, Default::default(), DType::F32, &dev);
    let x = Tensor::randn(0f32, 1., (5105, 64), &dev).expect("x");
    let gn = d3former_backbone::GroupNorm::new(vb.pp("gn"), 16, 64).expect("gn");
    let lin = candle_nn::linear(64, 128, vb.pp("lin")).expect("lin");
    let idx = Tensor::from_vec(
        (0..5105u32 * 24)
            .map(|i| (i * 7919) % 5105)
            .collect::<Vec<u32>>(),
        5105 * 24,
        &dev,
    )
    .expect("idx");
    let mut g = c.benchmark_group("ops_5105x64");
    g.sample_size(30);
    g.bench_function("group_norm", |b| b.iter(|| gn.forward(&x).expect("gn")));
    g.bench_function("leaky_relu", |b| {
        b.iter(|| d3former_backbone::leaky_relu(&x).expect("lr"))
    });
    g.bench_function("linear_64_128", |b| {
        b.iter(|| lin.forward(&x).expect("lin"))
    });
    g.bench_function("index_select_x24", |b| {
        b.iter(|| x.index_select(&idx, 0).expect("is"))
    });
    g.bench_function("add", |b| b.iter(|| (&x + &x).expect("add")));
    g.bench_function("sum_dim0", |b| b.iter(|| x.sum_keepdim(0).expect("s")));
    g.finish();
}

criterion_group!(benches, matmul_peak, ops, forward);
criterion_main!(benches);
