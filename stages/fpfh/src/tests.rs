//! Behaviour tests of describe + match on synthetic surfaces.

use d3former_common::{PointCloud, Transform};
use nalgebra::{Rotation3, Vector3};

use d3former_common::geometry::NormalOrientation;

use crate::{Fpfh, FpfhConfig, FPFH_BINS_PER_FEATURE};

/// An irregular height field z = 1 + f(x, y) on [0, 1]^2, spacing 1 cm, jittered
/// (deterministically) so no two distances tie.
fn surface() -> PointCloud {
    let mut pts = Vec::new();
    for i in 0..60 {
        for j in 0..60 {
            let h = ((i * 7919 + j * 104729) % 1000) as f32 / 1000.0;
            let x = i as f32 * 0.01 + 0.002 * h;
            let y = j as f32 * 0.01 + 0.002 * (1.0 - h);
            let z = 1.0
                + 0.05 * (9.0 * x).sin() * (6.0 * y).cos()
                + 0.03 * (17.0 * x * y).sin()
                + 0.04 * (x - 0.4).powi(2);
            pts.push([x, y, z]);
        }
    }
    PointCloud::new(pts)
}

/// Voxel 1 mm keeps every point of [`surface`] as is; radii 4 cm (normals) and 8 cm.
fn config() -> FpfhConfig {
    FpfhConfig {
        normal_radius_factor: 40.0,
        feature_radius_factor: 80.0,
        ..FpfhConfig::indoor(0.001)
    }
}

fn rotation() -> Transform {
    Rotation3::from_axis_angle(
        &nalgebra::Unit::new_normalize(Vector3::new(0.3, -1.0, 0.5)),
        0.9,
    )
    .to_homogeneous()
}

#[test]
fn blocks_sum_to_200_and_normals_are_unit() {
    let d = Fpfh::new(config()).unwrap().describe(&surface()).unwrap();
    assert_eq!(d.points.len(), 3600);
    for (h, n) in d.descriptors.iter().zip(&d.normals) {
        for b in 0..3 {
            let s: f32 = h[b * FPFH_BINS_PER_FEATURE..(b + 1) * FPFH_BINS_PER_FEATURE]
                .iter()
                .sum();
            assert!((s - 200.0).abs() < 1e-2, "{s}");
        }
        assert!(h.iter().all(|&x| x >= 0.0));
        assert!(((n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt() - 1.0).abs() < 1e-5);
    }
    // With a known sensor position the normals face it: the surface is above the origin.
    let towards = FpfhConfig {
        normal_orientation: NormalOrientation::TowardsViewpoint([0.0; 3]),
        ..config()
    };
    let d = Fpfh::new(towards).unwrap().describe(&surface()).unwrap();
    assert!(d.normals.iter().all(|n| n[2] < 0.0));
}

/// The L1 distance between the descriptors of `cloud` and of `cloud` moved by `t`, point
/// by point: its median, 99th percentile and the share of points above 1 (of 600).
fn descriptor_change(fpfh: &Fpfh, cloud: &PointCloud, t: &Transform) -> (f32, f32, f32) {
    let a = fpfh.describe(cloud).unwrap();
    let b = fpfh.describe(&cloud.transformed(t)).unwrap();
    assert_eq!(a.points.len(), b.points.len());
    let tree = d3former_common::geometry::KdTree3::new(&b.points).unwrap();
    let mut l1: Vec<f32> = a
        .points
        .iter()
        .zip(&a.descriptors)
        .map(|(p, h)| {
            let (_, j) = tree
                .nearest(&d3former_common::cloud::transform_point(t, p))
                .unwrap();
            h.iter()
                .zip(&b.descriptors[j as usize])
                .map(|(x, y)| (x - y).abs())
                .sum()
        })
        .collect();
    l1.sort_by(f32::total_cmp);
    let changed = l1.iter().filter(|&&x| x > 1.0).count() as f32 / l1.len() as f32;
    (l1[l1.len() / 2], l1[l1.len() * 99 / 100], changed)
}

/// Turning the surface upside down about its own centre and moving it onto the coordinate
/// origin (which then lies on different sides of different parts of the wavy surface)
/// leaves the default descriptors as they were; orienting normals towards the origin does
/// not (so the test can fail: that was the old default).
#[test]
fn descriptors_do_not_depend_on_the_frame() {
    let cloud = surface();
    let c = d3former_common::geometry::centroid(&cloud.points);
    let flip = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let onto_origin = nalgebra::Translation3::from(-c).to_homogeneous();
    let t = onto_origin * d3former_common::geometry::turn_about(&flip, &c);
    let (median, p99, changed) = descriptor_change(&Fpfh::new(config()).unwrap(), &cloud, &t);
    assert!(
        median < 1e-3 && p99 < 1.0 && changed < 0.01,
        "median {median} p99 {p99} changed {changed}"
    );
    let origin = FpfhConfig {
        normal_orientation: NormalOrientation::TowardsViewpoint([0.0; 3]),
        ..config()
    };
    let (median, p99, changed) = descriptor_change(&Fpfh::new(origin).unwrap(), &cloud, &t);
    assert!(
        changed > 0.05,
        "origin-oriented descriptors barely changed: median {median} p99 {p99} changed {changed}"
    );
}

#[test]
fn descriptors_are_invariant_to_a_rotation() {
    let fpfh = Fpfh::new(config()).unwrap();
    let cloud = surface();
    let t = rotation();
    let a = fpfh.describe(&cloud).unwrap();
    let b = fpfh.describe(&cloud.transformed(&t)).unwrap();
    assert_eq!(a.points.len(), b.points.len());
    let tree = d3former_common::geometry::KdTree3::new(&b.points).unwrap();
    let mut l1: Vec<f32> = Vec::new();
    for (p, h) in a.points.iter().zip(&a.descriptors) {
        let q = d3former_common::cloud::transform_point(&t, p);
        let (d2, j) = tree.nearest(&q).unwrap();
        assert!(d2 < 1e-10);
        l1.push(
            h.iter()
                .zip(&b.descriptors[j as usize])
                .map(|(x, y)| (x - y).abs())
                .sum(),
        );
    }
    l1.sort_by(f32::total_cmp);
    // Total mass 600; bin-boundary rounding may move a few pair votes.
    let (median, p99) = (l1[l1.len() / 2], l1[l1.len() * 99 / 100]);
    assert!(median < 1e-3 && p99 < 1.0, "median {median} p99 {p99}");
}

#[test]
fn mutual_matching_finds_the_true_partners_of_a_rotated_copy() {
    let fpfh = Fpfh::new(config()).unwrap();
    let cloud = surface();
    let t = rotation();
    let a = fpfh.describe(&cloud).unwrap();
    let b = fpfh.describe(&cloud.transformed(&t)).unwrap();
    let c = fpfh.match_descriptors(&a, &b);
    assert!(c.is_consistent() && c.len() > 1000, "{}", c.len());
    let good = c
        .src
        .iter()
        .zip(&c.tgt)
        .filter(|(s, q)| {
            let p = d3former_common::cloud::transform_point(&t, s);
            (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f32>() < 1e-8
        })
        .count();
    assert!(good as f32 > 0.9 * c.len() as f32, "{good} / {}", c.len());
    // Deterministic: the same again.
    assert_eq!(fpfh.match_descriptors(&a, &b), c);
}

#[test]
fn bad_configs_and_clouds_are_errors() {
    assert!(Fpfh::new(FpfhConfig::indoor(0.0)).is_err());
    assert!(Fpfh::new(FpfhConfig {
        max_nn_normal: 2,
        ..FpfhConfig::indoor(0.05)
    })
    .is_err());
    let fpfh = Fpfh::new(FpfhConfig::indoor(0.05)).unwrap();
    assert!(fpfh
        .describe(&PointCloud::new(vec![[f32::NAN, 0.0, 0.0]]))
        .is_err());
    let empty = fpfh.describe(&PointCloud::default()).unwrap();
    assert!(empty.points.is_empty());
    assert!(fpfh.match_descriptors(&empty, &empty).is_empty());
}

/// The real 3DMatch pair (`shared/data` above the crate), tiled `k` times along x.
fn real_pair_tiled(k: usize) -> Option<(PointCloud, PointCloud)> {
    let mut dir = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let base = loop {
        let cand = dir.join("shared/data/real/3dmatch-redkitchen-0-6");
        if cand.is_dir() {
            break cand;
        }
        if !dir.pop() {
            return None;
        }
    };
    let tile = |c: PointCloud| {
        let pts = (0..k)
            .flat_map(|i| {
                c.points
                    .iter()
                    .map(move |p| [p[0] + 10.0 * i as f32, p[1], p[2]])
            })
            .collect();
        PointCloud::new(pts)
    };
    let read = |f: &str| d3former_common::io::read_cloud(base.join(f)).ok();
    Some((
        tile(read("source_cloud_bin_6.npy")?),
        tile(read("target_cloud_bin_0.npy")?),
    ))
}

fn pairs_of(
    c: &d3former_common::Correspondences,
) -> std::collections::HashSet<([u32; 3], [u32; 3])> {
    let bits = |p: &[f32; 3]| p.map(f32::to_bits);
    c.src
        .iter()
        .zip(&c.tgt)
        .map(|(s, t)| (bits(s), bits(t)))
        .collect()
}

#[test]
fn the_forest_keeps_the_mutual_matches_of_the_real_pair_and_auto_keeps_brute_force_there() {
    use crate::{match_descriptors, match_descriptors_with, NnConfig, NnMode};
    let fpfh = Fpfh::new(FpfhConfig::indoor(0.05)).unwrap();
    // Measured: 1.000 of the mutual matches at 1x (843) and 2x (1,565).
    for k in [1, 2] {
        let (s, t) = real_pair_tiled(k).expect("the real pair in shared/data");
        let (a, b) = (fpfh.describe(&s).unwrap(), fpfh.describe(&t).unwrap());
        let exact = match_descriptors_with(&a, &b, true, &NnConfig::with_mode(NnMode::Exact));
        let approx = match_descriptors_with(&a, &b, true, &NnConfig::with_mode(NnMode::Approx));
        let (e, f) = (pairs_of(&exact), pairs_of(&approx));
        let kept = e.intersection(&f).count() as f64 / e.len() as f64;
        assert!(
            kept >= 0.99,
            "{k}x: the forest kept {kept} of {} mutual matches",
            e.len()
        );
        assert!(
            f.len() as f64 <= 1.01 * e.len() as f64,
            "{k}x: {} forest matches vs {}",
            f.len(),
            e.len()
        );
        if k == 1 {
            // 4,144 x 5,105 descriptors: under the brute-force limit, the same result bit for bit.
            assert_eq!(match_descriptors(&a, &b, true), exact);
        }
    }
}

#[test]
fn the_eight_lane_spfh_gives_the_bits_of_the_scalar_one_on_the_real_pair() {
    use crate::histogram::{spfh, spfh_scalar};
    let fpfh = Fpfh::new(FpfhConfig::indoor(0.05)).unwrap();
    let cfg = fpfh.config().clone();
    let rf2 = cfg.feature_radius_m() * cfg.feature_radius_m();
    let (s, t) = real_pair_tiled(1).expect("the real pair in shared/data");
    for cloud in [s, t] {
        let (points, normals, nb) = fpfh.neighbourhoods(&cloud).unwrap();
        let bits = |h: Vec<[f32; crate::FPFH_BINS]>| -> Vec<[u32; crate::FPFH_BINS]> {
            h.iter().map(|r| r.map(f32::to_bits)).collect()
        };
        let fast = spfh(&points, &normals, &nb, rf2, cfg.max_nn_feature);
        let reference = spfh_scalar(&points, &normals, &nb, rf2, cfg.max_nn_feature);
        assert!(fast.len() > 4000);
        assert_eq!(bits(fast), bits(reference));
    }
}

#[test]
fn forest_matching_is_deterministic_across_thread_counts() {
    use crate::{match_descriptors_with, NnConfig, NnMode};
    let fpfh = Fpfh::new(FpfhConfig::indoor(0.05)).unwrap();
    let (s, t) = real_pair_tiled(2).expect("the real pair in shared/data");
    let (a, b) = (fpfh.describe(&s).unwrap(), fpfh.describe(&t).unwrap());
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| match_descriptors_with(&a, &b, true, &NnConfig::with_mode(NnMode::Approx)))
    };
    let one = run(1);
    assert!(one.len() > 1000);
    assert_eq!(one, run(2));
}
