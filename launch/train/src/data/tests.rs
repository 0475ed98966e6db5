use super::*;
use crate::testdata::write_layout;

fn residual(s: &Sample, pairs: &[(usize, usize)]) -> f64 {
    pairs
        .iter()
        .map(|&(i, j)| {
            let q = d3former_common::cloud::transform_point(&s.t_target_source, &s.source[j]);
            (0..3)
                .map(|c| (q[c] - s.target[i][c]) as f64)
                .map(|d| d * d)
                .sum::<f64>()
                .sqrt()
        })
        .fold(0.0, f64::max)
}

#[test]
fn epoch_order_is_a_seeded_permutation() {
    let a = epoch_order(3, 0, 50);
    let mut sorted = a.clone();
    sorted.sort_unstable();
    assert_eq!(sorted, (0..50).collect::<Vec<_>>());
    assert_eq!(a, epoch_order(3, 0, 50));
    assert_ne!(a, epoch_order(3, 1, 50));
    assert_ne!(a, epoch_order(4, 0, 50));
}

#[test]
fn augmentation_keeps_the_ground_truth_consistent() {
    // Source = T^-1 target exactly, so T maps each source point onto its target point.
    let target: Vec<[f32; 3]> = (0..20)
        .map(|i| [i as f32 * 0.3, (i % 5) as f32, 1.0 - (i % 3) as f32])
        .collect();
    let mut t = Transform::identity();
    t[(0, 3)] = 0.7;
    t[(2, 3)] = -0.2;
    let inv = t.try_inverse().unwrap();
    let source: Vec<[f32; 3]> = target
        .iter()
        .map(|p| d3former_common::cloud::transform_point(&inv, p))
        .collect();
    let pairs: Vec<(usize, usize)> = (0..20).map(|i| (i, i)).collect();
    for cfg in [
        DataConfig {
            noise_m: 0.0,
            ..defaults(Layout::ThreeDMatch)
        },
        DataConfig {
            noise_m: 0.0,
            ..defaults(Layout::Kitti)
        },
        DataConfig {
            noise_m: 0.0,
            tilt_max_deg: Some(5.0),
            ..defaults(Layout::Kitti)
        },
    ] {
        for k in 0..8u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(k);
            let s = Sample {
                name: "x".into(),
                target: target.clone(),
                source: source.clone(),
                t_target_source: t,
            };
            let out = augment(s, &cfg, &mut rng, 180.0);
            assert!(residual(&out, &pairs) < 1e-4, "{}", residual(&out, &pairs));
            assert!(
                out.target != target || out.source != source,
                "augmentation changed nothing"
            );
            // The transform stays rigid (KITTI scales both clouds alike).
            let r = out.t_target_source.fixed_view::<3, 3>(0, 0).into_owned();
            assert!(((r.transpose() * r) - nalgebra::Matrix3::identity()).norm() < 1e-9);
            // LiDAR-like turns (T has no rotation, so r is the turn or its inverse): the
            // vertical leaves z by the tilt only.
            if let Some(tilt) = cfg.tilt_max_deg {
                let z = (r * Vector3::z()).z.clamp(-1.0, 1.0);
                assert!(z.acos().to_degrees() <= tilt + 1e-6, "tilt {}", z.acos());
            }
        }
    }
    // Noise moves points by at most noise / 2 per coordinate (uniform, GeoTransformer's code).
    let cfg = DataConfig {
        rotate: false,
        ..defaults(Layout::ThreeDMatch)
    };
    let s = Sample {
        name: "x".into(),
        target: target.clone(),
        source: source.clone(),
        t_target_source: t,
    };
    let out = augment(s, &cfg, &mut ChaCha8Rng::seed_from_u64(1), 180.0);
    let moved = out
        .target
        .iter()
        .zip(&target)
        .flat_map(|(a, b)| (0..3).map(move |c| (a[c] - b[c]).abs()))
        .fold(0.0f32, f32::max);
    assert!(moved > 0.0 && moved <= 0.0025 + 1e-6, "{moved}");
}

#[test]
fn reads_the_split_and_loads_reproducible_samples() {
    let dir = tempfile::tempdir().unwrap();
    write_layout(dir.path(), 3);
    let train = PairSet::open(dir.path(), Layout::ThreeDMatch, "train").unwrap();
    assert_eq!(train.len(), 6);
    assert!(train.pairs[0].name.starts_with("scene-0/"));
    let val = PairSet::open(dir.path(), Layout::ThreeDMatch, "val").unwrap();
    assert_eq!(val.len(), 3);
    assert!(PairSet::open(dir.path(), Layout::ThreeDMatch, "test").is_err());
    let cfg = DataConfig {
        point_limit: 1000,
        ..defaults(Layout::ThreeDMatch)
    };
    let a = load_sample(&train.pairs[1], &cfg, 5, (2, 7, 0), true).unwrap();
    let b = load_sample(&train.pairs[1], &cfg, 5, (2, 7, 0), true).unwrap();
    let c = load_sample(&train.pairs[1], &cfg, 5, (3, 7, 0), true).unwrap();
    assert_eq!(a.target.len(), 1000);
    assert_eq!(
        (&a.target, &a.source, a.t_target_source),
        (&b.target, &b.source, b.t_target_source)
    );
    assert_ne!(a.target, c.target);
    let plain = load_sample(
        &train.pairs[1],
        &DataConfig {
            point_limit: 0,
            ..cfg
        },
        5,
        (2, 7, 0),
        false,
    )
    .unwrap();
    assert_eq!(plain.t_target_source, train.pairs[1].t_target_source);
}

fn defaults(layout: Layout) -> DataConfig {
    crate::TrainConfig::defaults(layout).unwrap().data
}
