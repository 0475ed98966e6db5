//! KITTI odometry files: `velodyne/NNNNNN.bin` (x y z intensity, f32 LE),
//! `poses/NN.txt` (row-major top 3x4 of each sensor -> world pose, one a line)
//! and pair lists `seq frame_target frame_source`.

use super::write_text;
use crate::error::{Result, SynthError};
use crate::sensor::LidarPoint;
use d3former_common::Transform;
use std::fmt::Write as _;
use std::path::Path;

pub fn write_velodyne_bin(path: &Path, points: &[LidarPoint]) -> Result<()> {
    let mut bytes = Vec::with_capacity(points.len() * 16);
    for p in points {
        for v in [p.xyz[0], p.xyz[1], p.xyz[2], p.intensity] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    std::fs::write(path, bytes).map_err(|e| SynthError::io(path, e))
}

pub fn write_poses(path: &Path, poses: &[Transform]) -> Result<()> {
    let mut s = String::new();
    for t in poses {
        let vals: Vec<String> = (0..3).flat_map(|r| (0..4).map(move |c| (r, c))).map(|(r, c)| format!("{:.9e}", t[(r, c)])).collect();
        let _ = writeln!(s, "{}", vals.join(" "));
    }
    write_text(path, &s)
}

/// Lines `seq frame_target frame_source` (sequence as two digits).
pub fn write_pairs(path: &Path, pairs: &[(usize, usize, usize)]) -> Result<()> {
    let mut s = String::new();
    for (seq, t, src) in pairs {
        let _ = writeln!(s, "{seq:02} {t} {src}");
    }
    write_text(path, &s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bin_and_poses_round_trip_by_hand() {
        let dir = tempfile::tempdir().unwrap();
        let bin = dir.path().join("000000.bin");
        write_velodyne_bin(&bin, &[LidarPoint { xyz: [1.0, -2.0, 0.5], intensity: 0.25 }]).unwrap();
        let b = std::fs::read(&bin).unwrap();
        assert_eq!(b.len(), 16);
        assert_eq!(f32::from_le_bytes([b[4], b[5], b[6], b[7]]), -2.0);
        let mut t = Transform::identity();
        t[(1, 3)] = 3.5;
        write_poses(&dir.path().join("00.txt"), &[t]).unwrap();
        let line = std::fs::read_to_string(dir.path().join("00.txt")).unwrap();
        let v: Vec<f64> = line.split_whitespace().map(|x| x.parse().unwrap()).collect();
        assert_eq!(v, [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 3.5, 0.0, 0.0, 1.0, 0.0]);
    }
}
