//! A tiny 3DMatch-like dataset written by the tests themselves (tests only).

use std::fmt::Write as _;
use std::path::Path;

use d3former_common::{io::write_ply, PointCloud, Transform};
use nalgebra::{Rotation3, Translation3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Points on the floor, two walls and a box of a 2 m room (0.04 m spacing, jittered).
pub fn room(seed: u64) -> Vec<[f32; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut pts = Vec::new();
    let n = 50;
    for i in 0..n {
        for j in 0..n {
            let (u, v) = (i as f32 * 0.04, j as f32 * 0.04);
            pts.push([u, v, 0.0]);
            pts.push([u, 0.0, v]);
            pts.push([0.0, u, v]);
            if i < 10 && j < 10 {
                pts.push([1.0 + u, 1.0 + v, 0.4]);
            }
        }
    }
    for p in &mut pts {
        for c in p.iter_mut() {
            *c += rng.random_range(-0.004..0.004);
        }
    }
    pts
}

/// `scenes` scenes of 3 fragments each (the room seen from 3 poses, cropped
/// differently); all scenes in train.txt except the last in val.txt.
pub fn write_layout(root: &Path, scenes: usize) {
    let mut train = String::new();
    let mut val = String::new();
    for s in 0..scenes {
        let name = format!("scene-{s}");
        let world = room(s as u64);
        let frag_dir = root.join("fragments").join(&name);
        let gt_dir = root.join("3dmatch").join(&name);
        std::fs::create_dir_all(&frag_dir).unwrap();
        std::fs::create_dir_all(&gt_dir).unwrap();
        let mut poses = Vec::new();
        for f in 0..3 {
            let a = 0.3 * f as f64 + 0.1 * s as f64;
            let pose: Transform = (Translation3::new(0.1 * f as f64, -0.05 * f as f64, 0.02)
                * Rotation3::from_euler_angles(0.05, -0.1, a))
            .to_homogeneous();
            let inv = pose.try_inverse().unwrap();
            let lo = 0.3 * f as f32;
            let pts: Vec<[f32; 3]> = world
                .iter()
                .filter(|p| p[0] + p[1] >= lo && p[0] + p[1] <= lo + 2.6)
                .map(|p| d3former_common::cloud::transform_point(&inv, p))
                .collect();
            write_ply(
                &frag_dir.join(format!("cloud_bin_{f}.ply")),
                &PointCloud::new(pts),
            )
            .unwrap();
            std::fs::copy(
                frag_dir.join(format!("cloud_bin_{f}.ply")),
                gt_dir.join(format!("cloud_bin_{f}.ply")),
            )
            .unwrap();
            poses.push(pose);
        }
        let mut log = String::new();
        for (i, j) in [(0usize, 1usize), (0, 2), (1, 2)] {
            let t = poses[i].try_inverse().unwrap() * poses[j];
            let _ = writeln!(log, "{i}\t {j}\t 3\t");
            for r in 0..4 {
                let _ = writeln!(
                    log,
                    " {} {} {} {}",
                    t[(r, 0)],
                    t[(r, 1)],
                    t[(r, 2)],
                    t[(r, 3)]
                );
            }
        }
        std::fs::write(gt_dir.join("gt.log"), log).unwrap();
        if s + 1 == scenes && scenes > 1 {
            val += &format!("{name}\n");
        } else {
            train += &format!("{name}\n");
        }
    }
    std::fs::create_dir_all(root.join("splits")).unwrap();
    std::fs::write(root.join("splits/train.txt"), train).unwrap();
    std::fs::write(root.join("splits/val.txt"), val).unwrap();
    std::fs::write(root.join("splits/test.txt"), "").unwrap();
}
