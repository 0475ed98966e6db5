use super::{read_err, tmp};
use crate::io::kitti::{
    read_pairs, read_poses, rigid_inverse, velodyne_path, write_pairs, write_poses,
};
use crate::io::*;
use crate::{PointCloud, Transform};
use nalgebra::Vector3;
use std::fs;

fn pose(axis_angle: [f64; 3], t: [f64; 3]) -> Transform {
    let mut p = Transform::new_rotation(Vector3::from(axis_angle));
    p[(0, 3)] = t[0];
    p[(1, 3)] = t[1];
    p[(2, 3)] = t[2];
    p
}

fn root_with_poses(poses: &[Transform]) -> tempfile::TempDir {
    let d = tmp();
    fs::create_dir_all(d.path().join("poses")).unwrap();
    fs::create_dir_all(d.path().join("sequences/08/velodyne")).unwrap();
    write_poses(d.path().join("poses/08.txt"), poses).unwrap();
    write_pairs(
        d.path().join("pairs_test.txt"),
        &[
            KittiPairId {
                seq: 8,
                target: 0,
                source: 1,
            },
            KittiPairId {
                seq: 8,
                target: 2,
                source: 1,
            },
        ],
    )
    .unwrap();
    d
}

#[test]
fn pairs_from_lidar_poses_and_calib() {
    let poses = [
        pose([0.0; 3], [0.0; 3]),
        pose([0.0, 0.0, 0.2], [3.0, -1.0, 0.1]),
        pose([0.01, 0.0, 0.4], [6.0, -2.5, 0.2]),
    ];
    let d = root_with_poses(&poses);
    let b = KittiBenchmark::open(d.path(), "test").unwrap();
    assert_eq!(b.pairs.len(), 2);
    let p = &b.pairs[1];
    assert_eq!((p.seq, p.target, p.source), (8, 2, 1));
    // A source point x sits in the world at P_s x; the pair maps it to P_t^-1 P_s x.
    let x = nalgebra::Point3::new(1.0, 2.0, 3.0);
    let world = poses[1].transform_point(&x);
    let in_target = p.t_target_source.transform_point(&x);
    assert!((poses[2].transform_point(&in_target) - world).norm() < 1e-12);
    assert_eq!(
        b.velodyne_path(8, 12),
        d.path().join("sequences/08/velodyne/000012.bin")
    );
    write_velodyne(
        &velodyne_path(d.path(), 8, 1),
        &PointCloud::new(vec![[1.0, 2.0, 3.0]]),
        None,
    )
    .unwrap();
    assert_eq!(read_cloud(b.velodyne_path(8, 1)).unwrap().len(), 1);
    // With calib: lidar poses are Tr^-1 P Tr, so the pair is Tr^-1 (P_t^-1 P_s) Tr.
    let tr = pose([1.2, -1.2, 1.2], [0.27, 0.0, -0.08]);
    let mut calib = String::from("P0: 1 0 0 0 0 1 0 0 0 0 1 0\nTr:");
    for r in 0..3 {
        for c in 0..4 {
            calib.push_str(&format!(" {}", tr[(r, c)]));
        }
    }
    fs::write(d.path().join("sequences/08/calib.txt"), calib + "\n").unwrap();
    let c = KittiBenchmark::open(d.path(), "test").unwrap();
    let want = rigid_inverse(&tr) * rigid_inverse(&poses[2]) * poses[1] * tr;
    assert!((c.pairs[1].t_target_source - want).abs().max() < 1e-9);
    assert!(
        (rigid_inverse(&tr) * tr - Transform::identity())
            .abs()
            .max()
            < 1e-12
    );
}

#[test]
fn poses_and_pairs_round_trip() {
    let d = tmp();
    let poses = vec![
        pose([0.3, -0.1, 2.0], [1.0 / 3.0, 1e-9, -250.5]),
        Transform::identity(),
    ];
    write_poses(d.path().join("p.txt"), &poses).unwrap();
    assert_eq!(read_poses(d.path().join("p.txt")).unwrap(), poses);
    let text = fs::read_to_string(d.path().join("p.txt")).unwrap();
    assert_eq!(text.lines().nth(1).unwrap().split(' ').count(), 12);
    let ids = vec![KittiPairId {
        seq: 10,
        target: 5,
        source: 0,
    }];
    write_pairs(d.path().join("l.txt"), &ids).unwrap();
    assert_eq!(read_pairs(d.path().join("l.txt")).unwrap(), ids);
}

#[test]
fn broken_kitti_roots() {
    let d = root_with_poses(&[Transform::identity(), Transform::identity()]);
    match KittiBenchmark::open(d.path(), "test").unwrap_err() {
        ScanError::BadLayout { path, msg } => {
            assert_eq!(path, d.path().join("poses/08.txt"));
            assert!(msg.contains("frame 2"), "{msg}");
        }
        e => panic!("{e}"),
    }
    assert_err!(KittiBenchmark::open(d.path(), "val").unwrap_err(), Io);
    let bad = |text: &[u8]| {
        read_err(&d, "pairs_bad.txt", text, |_| {
            KittiBenchmark::open(d.path(), "bad")
        })
    };
    assert_err!(bad(b"8 0 1\n8 0\n"), BadNumber, line: 2);
    assert_err!(bad(b"8 0 x\n"), BadNumber, line: 1);
    let poses = |text: &[u8]| read_err(&d, "poses.txt", text, |p| read_poses(p));
    let short = b"1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n";
    assert_err!(poses(short), BadTransform, at: Pos::Line(2));
    assert_err!(poses(b"1 0 0 0 0 1 0 0 0 0 2 0\n"), BadTransform, at: Pos::Line(1));
}
