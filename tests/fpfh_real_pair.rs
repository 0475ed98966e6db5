//! FPFH on the real 3DMatch pair (redkitchen fragments 6 -> 0): the share of
//! mutual matches that are true (|tgt - T_gt src| < 0.1 m).

mod support;

use d3former_common::cloud::transform_point;
use d3former_common::io::{read_cloud, read_transform};
use d3former_common::Correspondences;
use d3former_fpfh::{Fpfh, FpfhConfig};

fn inlier_ratio(c: &Correspondences, t: &d3former_common::Transform, thr_m: f32) -> f32 {
    let good = c
        .src
        .iter()
        .zip(&c.tgt)
        .filter(|(s, q)| {
            let p = transform_point(t, s);
            (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f32>() < thr_m * thr_m
        })
        .count();
    good as f32 / c.len().max(1) as f32
}

#[test]
fn real_pair_has_a_usable_inlier_ratio() {
    let dir = support::real("3dmatch-redkitchen-0-6");
    let src = read_cloud(dir.join("source_cloud_bin_6.npy")).unwrap();
    let tgt = read_cloud(dir.join("target_cloud_bin_0.npy")).unwrap();
    let t = read_transform(dir.join("T_target_source.txt")).unwrap();
    for voxel in [0.05f32, 0.03, 0.025] {
        let fpfh = Fpfh::new(FpfhConfig::indoor(voxel)).unwrap();
        let t0 = std::time::Instant::now();
        let a = fpfh.describe(&src).unwrap();
        let b = fpfh.describe(&tgt).unwrap();
        let t1 = t0.elapsed();
        let c = fpfh.match_descriptors(&a, &b);
        let t2 = t0.elapsed() - t1;
        let ir = inlier_ratio(&c, &t, 0.1);
        eprintln!(
            "voxel {voxel}: {} + {} points, {} mutual matches, inlier ratio {ir:.3}, describe {t1:?}, match {t2:?}",
            a.points.len(),
            b.points.len(),
            c.len()
        );
        assert!(ir > 0.05, "voxel {voxel}: inlier ratio {ir}");
    }
}
