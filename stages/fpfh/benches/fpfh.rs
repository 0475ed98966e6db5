//! FPFH describe + mutual matching on the real 3DMatch pair (redkitchen 6 -> 0),
//! voxel 5 cm (and 2.5 cm for matching scale).
//!
//! `cargo bench -p d3former-fpfh --bench fpfh`

use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, Criterion};
use d3former_common::io::read_cloud;
use d3former_common::PointCloud;
use d3former_fpfh::{Fpfh, FpfhConfig};

fn pair() -> Option<(PointCloud, PointCloud)> {
    let mut dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    loop {
        let cand = dir.join("shared/data/real/3dmatch-redkitchen-0-6");
        if cand.is_dir() {
            let src = read_cloud(cand.join("source_cloud_bin_6.npy")).ok()?;
            let tgt = read_cloud(cand.join("target_cloud_bin_0.npy")).ok()?;
            return Some((src, tgt));
        }
        if !dir.pop() {
            return None;
        }
    }
}

fn bench(c: &mut Criterion) {
    let Some((src, tgt)) = pair() else {
        eprintln!("shared/data not found: nothing to bench");
        return;
    };
    for voxel in [0.05f32, 0.025] {
        let Ok(fpfh) = Fpfh::new(FpfhConfig::indoor(voxel)) else {
            return;
        };
        let (Ok(a), Ok(b)) = (fpfh.describe(&src), fpfh.describe(&tgt)) else {
            return;
        };
        let mut g = c.benchmark_group(format!("fpfh_redkitchen_v{voxel}"));
        g.sample_size(10);
        g.bench_function("describe_source", |bch| {
            bch.iter(|| fpfh.describe(&src).map(|d| d.points.len()))
        });
        g.bench_function("describe_target", |bch| {
            bch.iter(|| fpfh.describe(&tgt).map(|d| d.points.len()))
        });
        g.bench_function("match_mutual", |bch| {
            bch.iter(|| fpfh.match_descriptors(&a, &b).len())
        });
        g.bench_function("describe_both_and_match", |bch| {
            bch.iter(|| match (fpfh.describe(&src), fpfh.describe(&tgt)) {
                (Ok(a), Ok(b)) => fpfh.match_descriptors(&a, &b).len(),
                _ => 0,
            })
        });
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
