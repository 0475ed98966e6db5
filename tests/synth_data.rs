//! End to end: tiny indoor and outdoor datasets are written, read back through
//! the common benchmark readers, and their ground truth re-derived from the
//! written files; the bytes do not depend on the thread count.

use d3former_common::cloud::transform_point;
use d3former_common::geometry::KdTree3;
use d3former_common::io::{read_cloud, read_velodyne, KittiBenchmark, ThreeDMatchBenchmark};
use d3former_common::Transform;
use d3former_synth::{generate_indoor, IndoorConfig};
use d3former_synth::{generate_outdoor, OutdoorConfig};
use d3former_synth::{info_matrix, overlap_ratio, overlapping_points, OVERLAP_RADIUS_M};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn tiny_indoor() -> IndoorConfig {
    let mut cfg = IndoorConfig {
        seed: 7,
        scenes: 3,
        fragments_per_scene: 5,
        ..Default::default()
    };
    cfg.fragment.frames = 6;
    cfg.fragment.camera.pixel_stride = 3;
    cfg
}

fn tiny_outdoor() -> OutdoorConfig {
    let mut cfg = OutdoorConfig {
        seed: 3,
        sequences: 3,
        frames_per_sequence: 14,
        pair_stride: 4,
        ..Default::default()
    };
    cfg.lidar.azimuth_steps = 400;
    cfg.street.margin_m = 40.0;
    cfg
}

/// Every file under `dir` (relative path -> bytes, or the link target for symlinks).
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            let meta = p.symlink_metadata().unwrap();
            let rel = p.strip_prefix(dir).unwrap().to_path_buf();
            if meta.file_type().is_symlink() {
                out.insert(
                    rel,
                    std::fs::read_link(&p)
                        .unwrap()
                        .to_string_lossy()
                        .as_bytes()
                        .to_vec(),
                );
            } else if meta.is_dir() {
                stack.push(p);
            } else {
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

fn with_threads<T: Send>(n: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .unwrap()
        .install(f)
}

/// `generate` into `dir/a` on one thread and into `dir/b` on two; panics unless the two trees
/// are the same bytes. Returns `dir/a`, the first run's summary and its number of files.
fn generate_on_1_and_2_threads<S: Send>(
    dir: &Path,
    generate: impl Fn(&Path) -> S + Sync,
) -> (PathBuf, S, usize) {
    let (a, b) = (dir.join("a"), dir.join("b"));
    let sum = with_threads(1, || generate(&a));
    with_threads(2, || generate(&b));
    let (sa, sb) = (snapshot(&a), snapshot(&b));
    assert_eq!(sa, sb, "output depends on the thread count");
    (a, sum, sa.len())
}

#[test]
fn indoor_dataset_reads_back_with_consistent_ground_truth_and_is_thread_independent() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tiny_indoor();
    let (a, sum, files) =
        generate_on_1_and_2_threads(tmp.path(), |d| generate_indoor(d, &cfg, &|_| {}).unwrap());
    assert!(files > 30);
    assert_eq!(sum.fragments, 15);

    // Splits: every scene exactly once.
    let mut names: Vec<String> = ["train", "val", "test"]
        .iter()
        .flat_map(|s| {
            std::fs::read_to_string(a.join(format!("splits/{s}.txt")))
                .unwrap()
                .lines()
                .map(String::from)
                .collect::<Vec<_>>()
        })
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "synth-indoor-0000",
            "synth-indoor-0001",
            "synth-indoor-0002"
        ]
    );

    let mut checked = 0;
    let mut gt: BTreeMap<(String, usize, usize), Transform> = BTreeMap::new();
    for (bench, lo, hi) in [("3dmatch", 0.3, 1.0), ("3dlomatch", 0.1, 0.3)] {
        let b = ThreeDMatchBenchmark::open(a.join(bench)).unwrap();
        assert_eq!(b.scenes.len(), 3);
        for scene in &b.scenes {
            for p in &scene.pairs {
                let tgt = read_cloud(scene.fragment_path(p.target).unwrap()).unwrap();
                let src = read_cloud(scene.fragment_path(p.source).unwrap()).unwrap();
                let tree = KdTree3::new(&tgt.points).unwrap();
                // The overlap recomputed from the written files is the written one.
                let ov = overlap_ratio(&tree, &src.points, &p.t_target_source, OVERLAP_RADIUS_M);
                let written = p.overlap.expect("gt_overlap.log entry");
                assert!(
                    (ov - written).abs() < 1e-9,
                    "{} {}-{}: {ov} vs {written}",
                    scene.name,
                    p.target,
                    p.source
                );
                assert!(
                    ov > lo && ov <= hi + 1e-12
                        || (bench == "3dlomatch" && (ov - lo).abs() < 1e-12)
                );
                // The written info matrix is that of the overlapping points.
                let info = info_matrix(&overlapping_points(
                    &tree,
                    &src.points,
                    &p.t_target_source,
                    OVERLAP_RADIUS_M,
                ));
                let written_info = p.info.expect("gt.info block");
                assert!((info - written_info).norm() <= 1e-9 * info.norm().max(1.0));
                // The GT is right, not merely self-consistent: the inverse (or no)
                // motion explains the data far worse.
                let inv = p.t_target_source.try_inverse().unwrap();
                let moved = (p.t_target_source - Transform::identity()).norm() > 0.1;
                if moved && ov > 0.3 {
                    assert!(overlap_ratio(&tree, &src.points, &inv, OVERLAP_RADIUS_M) < ov - 0.05);
                }
                let r = p.t_target_source.fixed_view::<3, 3>(0, 0);
                assert!((r * r.transpose() - nalgebra::Matrix3::identity()).norm() < 1e-9);
                gt.insert((scene.name.clone(), p.target, p.source), p.t_target_source);
                checked += 1;
            }
        }
    }
    assert!(checked >= 5, "only {checked} pairs");
    // Poses compose: T_ik = T_ij T_jk wherever all three pairs were written.
    let mut triangles = 0;
    for ((s, i, j), t_ij) in &gt {
        for ((s2, j2, k), t_jk) in gt.range((s.clone(), *j, 0)..) {
            if s2 != s || j2 != j {
                break;
            }
            if let Some(t_ik) = gt.get(&(s.clone(), *i, *k)) {
                assert!((t_ij * t_jk - t_ik).norm() < 1e-9);
                triangles += 1;
            }
        }
    }
    assert!(triangles > 0);
}

#[test]
fn outdoor_dataset_reads_back_with_consistent_ground_truth_and_is_thread_independent() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tiny_outdoor();
    let (a, sum, _) =
        generate_on_1_and_2_threads(tmp.path(), |d| generate_outdoor(d, &cfg, &|_| {}).unwrap());
    assert_eq!(sum.sweeps, 42);
    let mut total = 0;
    for split in ["train", "val", "test"] {
        let bench = KittiBenchmark::open(&a, split).unwrap();
        for p in &bench.pairs {
            let t = &p.t_target_source;
            let dist = t.fixed_view::<3, 1>(0, 3).norm();
            assert!(
                (5.0 - 1e-9..=10.0 + 1e-9).contains(&dist),
                "pair {}-{} {dist} m apart",
                p.target,
                p.source
            );
            let tgt = read_velodyne(&bench.velodyne_path(p.seq, p.target)).unwrap();
            let src = read_velodyne(&bench.velodyne_path(p.seq, p.source)).unwrap();
            let tree = KdTree3::new(&tgt.points).unwrap();
            let near = |m: &Transform| {
                src.points
                    .iter()
                    .filter(|q| {
                        tree.nearest(&transform_point(m, q))
                            .is_some_and(|(d2, _)| d2 < 0.3 * 0.3)
                    })
                    .count() as f64
                    / src.len() as f64
            };
            let (good, bad) = (near(t), near(&t.try_inverse().unwrap()));
            assert!(
                good > 0.5 && good > bad + 0.1,
                "GT explains {good} of the points, its inverse {bad}"
            );
            total += 1;
        }
    }
    assert_eq!(total, sum.pairs.len());
    assert!(total >= 6);
}
