//! Criterion benches of the three estimators on synthetic correspondences:
//! svd on 5000, lgr on 256 patches x 20, ransac-50k on 5000 with 70% outliers.
//!
//! `cargo bench -p d3former-pose --bench estimators`

use std::hint::black_box;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use d3former_common::cloud::transform_point;
use d3former_common::{Correspondences, Transform};
use d3former_pose::{to_transform, weighted_svd, Lgr, LgrConfig, Ransac, RansacConfig};
use nalgebra::{Rotation3, Unit, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn pose() -> Transform {
    let r = Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(0.3, -1.0, 0.5)), 1.1);
    to_transform(r.matrix(), &Vector3::new(0.4, -0.2, 0.9))
}

fn point(rng: &mut ChaCha8Rng, h: f32) -> [f32; 3] {
    [
        rng.random_range(-h..h),
        rng.random_range(-h..h),
        rng.random_range(-h..h),
    ]
}

/// `patches` x `per_patch` correspondences; a share `inliers` (of points or of patches
/// when `by_patch`) follows the pose with 1 cm noise, the rest pair random points.
fn synthetic(patches: u32, per_patch: usize, inliers: f64, by_patch: bool) -> Correspondences {
    let t = pose();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut c = Correspondences::default();
    for p in 0..patches {
        let centre = point(&mut rng, 1.5);
        let patch_inlier = rng.random_bool(inliers);
        for _ in 0..per_patch {
            let q = point(&mut rng, if by_patch { 0.1 } else { 1.5 });
            let s = if by_patch {
                [centre[0] + q[0], centre[1] + q[1], centre[2] + q[2]]
            } else {
                q
            };
            let inlier = if by_patch {
                patch_inlier
            } else {
                rng.random_bool(inliers)
            };
            let mut tgt = if inlier {
                transform_point(&t, &s)
            } else {
                point(&mut rng, 1.5)
            };
            for x in &mut tgt {
                *x += rng.random_range(-0.01..0.01);
            }
            c.push(s, tgt, rng.random_range(0.2..1.0), p);
        }
    }
    c
}

/// Times one run of `ransac` (50k iterations, the indoor preset's) on `corr` and prints it
/// as iterations a second with what it scored: the speed of a single run, which criterion's
/// statistics over many runs do not show.
fn report_one_run(name: &str, ransac: &Ransac, corr: &Correspondences) {
    let start = Instant::now();
    let res = ransac.forward(corr).expect("ransac");
    let secs = start.elapsed().as_secs_f64();
    eprintln!(
        "{name}: one run {:.1} ms = {:.0} iterations/s, {} hypotheses scored, {} inliers",
        secs * 1e3,
        50_000.0 / secs,
        res.num_hypotheses_scored,
        res.num_inliers
    );
}

fn bench(c: &mut Criterion) {
    let clean = synthetic(1, 5000, 1.0, false);
    c.bench_function("svd_5000", |b| {
        b.iter(|| weighted_svd(black_box(&clean.src), &clean.tgt, Some(&clean.weights)))
    });

    let patchy = synthetic(256, 20, 0.3, true);
    let lgr = Lgr::new(LgrConfig::indoor()).expect("config");
    c.bench_function("lgr_256x20", |b| b.iter(|| lgr.forward(black_box(&patchy))));

    let noisy = synthetic(1, 5000, 0.3, false);
    let ransac = Ransac::new(RansacConfig::indoor()).expect("config");
    report_one_run("ransac_50k_5000", &ransac, &noisy);
    let mut group = c.benchmark_group("ransac");
    group.sample_size(10);
    group.bench_function("ransac_50k_5000_70pct_outliers", |b| {
        b.iter(|| ransac.forward(black_box(&noisy)))
    });
    // Worst case for the scorer: no edge check, so every sample that fits itself is
    // scored over all 5000 correspondences.
    let unchecked = Ransac::new(RansacConfig {
        edge_length_ratio: 0.0,
        ..RansacConfig::indoor()
    })
    .expect("config");
    report_one_run("ransac_50k_5000_no_edge_check", &unchecked, &noisy);
    group.bench_function("ransac_50k_5000_no_edge_check", |b| {
        b.iter(|| unchecked.forward(black_box(&noisy)))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
