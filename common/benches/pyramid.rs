//! Pyramid of a real 3DMatch fragment (redkitchen cloud_bin_0, 18,977 points),
//! 3dmatch preset; plus its parts (voxel grid, kd-tree build, one radius table).
//!
//! `cargo bench -p d3former-common --bench pyramid`

use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, Criterion};
use d3former_common::geometry::{
    build_pyramid, radius_neighbors_with_tree, voxel_downsample, KdTree3, PyramidConfig,
};

mod support;
use support::shared_data;

/// A minimal reader for the `(N, 3)` little-endian float64 NPY test fragment.
fn read_npy_f64_n3(path: &PathBuf) -> Vec<[f32; 3]> {
    let b = std::fs::read(path).expect("fragment readable");
    assert_eq!(&b[..6], b"\x93NUMPY", "not an NPY file");
    let header_len = u16::from_le_bytes([b[8], b[9]]) as usize;
    let header = String::from_utf8_lossy(&b[10..10 + header_len]);
    assert!(
        header.contains("'<f8'") && header.contains("False"),
        "expected (N,3) <f8 C order: {header}"
    );
    b[10 + header_len..]
        .chunks_exact(24)
        .map(|c| {
            let f = |o: usize| f64::from_le_bytes(c[o..o + 8].try_into().unwrap_or([0; 8])) as f32;
            [f(0), f(8), f(16)]
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let path = shared_data().join("real/3dmatch-redkitchen-0-6/target_cloud_bin_0.npy");
    let points = read_npy_f64_n3(&path);
    let cfg = PyramidConfig::threedmatch();
    let mut g = c.benchmark_group("pyramid_3dmatch_18977");
    g.sample_size(20);
    g.bench_function("build_pyramid", |b| {
        b.iter(|| build_pyramid(&points, &cfg).map(|p| p.levels.len()))
    });
    let stage0 = voxel_downsample(&points, cfg.init_voxel_size)
        .map(|v| v.points)
        .unwrap_or_default();
    g.bench_function("voxel_downsample_0.025", |b| {
        b.iter(|| voxel_downsample(&points, 0.025).map(|v| v.points.len()))
    });
    g.bench_function("kdtree_build_stage0", |b| {
        b.iter(|| KdTree3::new(&stage0).map(|t| t.len()))
    });
    if let Ok(tree) = KdTree3::new(&stage0) {
        g.bench_function("radius_table_stage0", |b| {
            b.iter(|| {
                radius_neighbors_with_tree(&tree, &stage0, cfg.init_radius, cfg.neighbor_limits[0])
                    .map(|t| t.k)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
