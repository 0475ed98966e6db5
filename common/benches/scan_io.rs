//! Scan readers on the real test data: the 69k-point binary PCD LiDAR sweep,
//! the 19k-point float64 NPY 3DMatch fragment, the KPConv kernel PLY, and a
//! binary PLY round trip of the sweep.
//!
//! `cargo bench -p d3former-common --bench scan_io`

use criterion::{criterion_group, criterion_main, Criterion};
use d3former_common::io::{read_cloud, read_gt_log, write_ply};

mod support;
use support::shared_data;

fn bench(c: &mut Criterion) {
    let data = shared_data();
    let pcd = data.join("real/lidar-urban-pair/source.pcd");
    let npy = data.join("real/3dmatch-redkitchen-0-6/target_cloud_bin_0.npy");
    let gt = data.join("real/3dmatch-benchmark-redkitchen/gt.log");
    c.bench_function("read_pcd_binary_69k", |b| {
        b.iter(|| read_cloud(&pcd).expect("pcd"))
    });
    c.bench_function("read_npy_f64_19k", |b| {
        b.iter(|| read_cloud(&npy).expect("npy"))
    });
    c.bench_function("read_gt_log_506_pairs", |b| {
        b.iter(|| read_gt_log(&gt).expect("gt.log"))
    });
    let cloud = read_cloud(&pcd).expect("pcd");
    let dir = tempfile::tempdir().expect("tempdir");
    let ply = dir.path().join("sweep.ply");
    c.bench_function("write_ply_69k", |b| {
        b.iter(|| write_ply(&ply, &cloud).expect("write"))
    });
    c.bench_function("read_ply_binary_69k", |b| {
        b.iter(|| read_cloud(&ply).expect("ply"))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(2));
    targets = bench
}
criterion_main!(benches);
