//! Feature-space nearest neighbours on the real 3DMatch pair tiled k = 1, 2, 4, 8 times
//! (voxel 5 cm): brute force against the kd-forest, time (criterion) and the share of brute
//! force's mutual matches the forest keeps (printed).
//!
//! `cargo bench -p d3former-fpfh --bench nearest [-- FILTER]`; `NEAREST_TILES=1,2` picks k.

use std::collections::HashSet;
use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, Criterion};
use d3former_common::io::read_cloud;
use d3former_common::{Correspondences, PointCloud};
use d3former_fpfh::{match_descriptors_with, Fpfh, FpfhConfig, NnConfig, NnMode};

fn pair() -> Option<(PointCloud, PointCloud)> {
    let mut dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    loop {
        let cand = dir.join("shared/data/real/3dmatch-redkitchen-0-6");
        if cand.is_dir() {
            return Some((
                read_cloud(cand.join("source_cloud_bin_6.npy")).ok()?,
                read_cloud(cand.join("target_cloud_bin_0.npy")).ok()?,
            ));
        }
        if !dir.pop() {
            return None;
        }
    }
}

fn tiled(c: &PointCloud, k: usize) -> PointCloud {
    PointCloud::new(
        (0..k)
            .flat_map(|i| {
                c.points
                    .iter()
                    .map(move |p| [p[0] + 10.0 * i as f32, p[1], p[2]])
            })
            .collect(),
    )
}

fn set(c: &Correspondences) -> HashSet<([u32; 3], [u32; 3])> {
    c.src
        .iter()
        .zip(&c.tgt)
        .map(|(s, t)| (s.map(f32::to_bits), t.map(f32::to_bits)))
        .collect()
}

fn bench(c: &mut Criterion) {
    let Some((src, tgt)) = pair() else {
        eprintln!("shared/data not found: nothing to bench");
        return;
    };
    let tiles: Vec<usize> = std::env::var("NEAREST_TILES")
        .ok()
        .map(|s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![1, 2, 4, 8]);
    let Ok(fpfh) = Fpfh::new(FpfhConfig::indoor(0.05)) else {
        return;
    };
    let (exact, approx) = (
        NnConfig::with_mode(NnMode::Exact),
        NnConfig::with_mode(NnMode::Approx),
    );
    for k in tiles {
        let (Ok(a), Ok(b)) = (
            fpfh.describe(&tiled(&src, k)),
            fpfh.describe(&tiled(&tgt, k)),
        ) else {
            return;
        };
        let (e, f) = (
            match_descriptors_with(&a, &b, true, &exact),
            match_descriptors_with(&a, &b, true, &approx),
        );
        let (se, sf) = (set(&e), set(&f));
        let kept = se.intersection(&sf).count();
        eprintln!(
            "{k}x: {} x {} descriptors: brute force {} mutual matches, forest {} ({kept} of them brute force's: {:.3})",
            a.points.len(),
            b.points.len(),
            se.len(),
            sf.len(),
            kept as f64 / se.len().max(1) as f64
        );
        let mut g = c.benchmark_group(format!("nearest_{k}x"));
        g.sample_size(10);
        g.bench_function("brute_force", |bch| {
            bch.iter(|| match_descriptors_with(&a, &b, true, &exact).len())
        });
        g.bench_function("forest", |bch| {
            bch.iter(|| match_descriptors_with(&a, &b, true, &approx).len())
        });
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
