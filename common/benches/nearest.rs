//! The fitness evaluation's nearest-target search on the real LiDAR pair
//! (`real/lidar-urban-pair`, 69k target points, the source moved by the ground truth):
//! the target's kd-tree, then the nearest target point of every source point; the same
//! with the grid of `geometry::NearGrid` at the outdoor threshold (0.3 m, `register`'s on this pair).
//!
//! `cargo bench -p d3former-common --bench nearest`

use criterion::{criterion_group, criterion_main, Criterion};
use d3former_common::geometry::{nearest_batch, KdTree3, NearGrid};
use d3former_common::io::{read_cloud, read_transform};
use rayon::prelude::*;

mod support;
use support::shared_data;

fn bench(c: &mut Criterion) {
    let dir = shared_data().join("real/lidar-urban-pair");
    let target = read_cloud(dir.join("target.pcd")).expect("target.pcd");
    let source = read_cloud(dir.join("source.pcd")).expect("source.pcd");
    let t = read_transform(dir.join("T_target_source.txt")).expect("T_target_source.txt");
    let moved = source.transformed(&t).points;
    let mut g = c.benchmark_group(format!("lidar_nearest_{}x{}", moved.len(), target.len()));
    g.sample_size(20);
    g.bench_function("kdtree_build", |b| {
        b.iter(|| KdTree3::new(&target.points).map(|t| t.len()))
    });
    let tree = KdTree3::new(&target.points).expect("a tree");
    g.bench_function("nearest_batch", |b| {
        b.iter(|| nearest_batch(&tree, &moved).len())
    });
    // The same queries in voxel-key order (cache locality of the tree walk).
    let mut sorted = moved.clone();
    sorted.sort_by_key(|p| {
        let k = |x: f32| ((x / 2.0).floor() as i64 + (1 << 20)) as u64;
        (k(p[2]) << 42) | (k(p[1]) << 21) | k(p[0])
    });
    g.bench_function("nearest_batch_sorted", |b| {
        b.iter(|| nearest_batch(&tree, &sorted).len())
    });
    // The fitness threshold of the outdoor scene.
    g.bench_function("near_grid_build_0.3", |b| {
        b.iter(|| NearGrid::new(&target.points, 0.3).map(|g| g.len()))
    });
    let grid = NearGrid::new(&target.points, 0.3).expect("a grid");
    g.bench_function("near_grid_queries_0.3", |b| {
        b.iter(|| {
            moved
                .par_iter()
                .map(|q| grid.nearest_d2(q))
                .collect::<Vec<_>>()
                .len()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
