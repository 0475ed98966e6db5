//! The KITTI odometry benchmark layout.
//!
//! ```text
//! root/sequences/<NN>/velodyne/<NNNNNN>.bin   scans (see super::velodyne)
//! root/sequences/<NN>/calib.txt               optional; its `Tr:` line maps velodyne -> camera
//! root/poses/<NN>.txt                         12 numbers a line: 3x4 pose of frame k in the world
//! root/pairs_<split>.txt                      `seq frame_target frame_source` a line
//! ```
//!
//! Real KITTI poses are camera (left gray) poses; with a `calib.txt` that has
//! a `Tr:` (or `Tr_velo_to_cam:`) line the lidar pose of a frame is
//! `Tr^-1 * P * Tr`. Without calib the poses are taken as lidar poses already:
//! that is what the synthetic generator writes.

use super::bytes::write_file;
use super::error::{Pos, Result, ScanError};
use super::text::{check_rigid, indices, numbers, push_rows, text_lines, transform_from_rows};
use crate::Transform;
use std::collections::btree_map::{BTreeMap, Entry};
use std::path::{Path, PathBuf};

/// One pair of the list: sequence, target frame, source frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct KittiPairId {
    pub seq: usize,
    pub target: usize,
    pub source: usize,
}

/// A pair with its ground truth.
#[derive(Clone, Debug, PartialEq)]
pub struct KittiPair {
    pub seq: usize,
    pub target: usize,
    pub source: usize,
    /// `inv(P_target) * P_source` of the lidar poses: maps source into target.
    pub t_target_source: Transform,
}

/// A KITTI-layout root and one split's pairs.
#[derive(Clone, Debug, PartialEq)]
pub struct KittiBenchmark {
    pub root: PathBuf,
    pub pairs: Vec<KittiPair>,
}

impl KittiBenchmark {
    /// Reads `pairs_<split>.txt` and the poses (and calibs) of its sequences.
    pub fn open(root: impl AsRef<Path>, split: &str) -> Result<Self> {
        let root = root.as_ref();
        let list = root.join(format!("pairs_{split}.txt"));
        let ids = read_pairs(&list)?;
        let mut poses: BTreeMap<usize, Vec<Transform>> = BTreeMap::new();
        let mut pairs = Vec::with_capacity(ids.len());
        for id in ids {
            if let Entry::Vacant(e) = poses.entry(id.seq) {
                e.insert(lidar_poses(root, id.seq)?);
            }
            let seq_poses = &poses[&id.seq];
            let pose = |frame: usize| {
                seq_poses.get(frame).ok_or_else(|| ScanError::BadLayout {
                    path: pose_path(root, id.seq),
                    msg: format!(
                        "no pose for frame {frame} ({} poses), named in {}",
                        seq_poses.len(),
                        list.display()
                    ),
                })
            };
            let t = rigid_inverse(pose(id.target)?) * pose(id.source)?;
            pairs.push(KittiPair {
                seq: id.seq,
                target: id.target,
                source: id.source,
                t_target_source: t,
            });
        }
        Ok(Self {
            root: root.to_path_buf(),
            pairs,
        })
    }

    /// `root/sequences/<seq:02>/velodyne/<frame:06>.bin`.
    pub fn velodyne_path(&self, seq: usize, frame: usize) -> PathBuf {
        velodyne_path(&self.root, seq, frame)
    }
}

/// `root/sequences/<seq:02>/velodyne/<frame:06>.bin`.
pub fn velodyne_path(root: &Path, seq: usize, frame: usize) -> PathBuf {
    root.join("sequences")
        .join(format!("{seq:02}"))
        .join("velodyne")
        .join(format!("{frame:06}.bin"))
}

/// `root/poses/<seq:02>.txt`.
pub fn pose_path(root: &Path, seq: usize) -> PathBuf {
    root.join("poses").join(format!("{seq:02}.txt"))
}

/// Lidar poses of a sequence: `Tr^-1 * P * Tr` with a calib `Tr`, else `P`.
pub fn lidar_poses(root: &Path, seq: usize) -> Result<Vec<Transform>> {
    let poses = read_poses(pose_path(root, seq))?;
    let calib = root
        .join("sequences")
        .join(format!("{seq:02}"))
        .join("calib.txt");
    let tr = if calib.is_file() {
        read_calib_tr(&calib)?
    } else {
        None
    };
    Ok(match tr {
        Some(tr) => {
            let tr_inv = rigid_inverse(&tr);
            poses.iter().map(|p| tr_inv * p * tr).collect()
        }
        None => poses,
    })
}

/// Inverse of a rigid transform (`R^T`, `-R^T t`).
pub fn rigid_inverse(t: &Transform) -> Transform {
    let r = t.fixed_view::<3, 3>(0, 0).transpose();
    let tr = -(r * t.fixed_view::<3, 1>(0, 3));
    let mut out = Transform::identity();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    out.fixed_view_mut::<3, 1>(0, 3).copy_from(&tr);
    out
}

/// The rigid motion of the 12 row-major 3x4 numbers `v` of line `line`, as poses and calib
/// files hold them; `msg` words the error for any other count (given that count).
fn rigid_3x4(
    path: &Path,
    line: usize,
    v: &[f64],
    msg: impl FnOnce(usize) -> String,
) -> Result<Transform> {
    let t = transform_from_rows(v)
        .filter(|_| v.len() == 12)
        .ok_or_else(|| ScanError::BadTransform {
            path: path.to_path_buf(),
            at: Pos::Line(line),
            msg: msg(v.len()),
        })?;
    check_rigid(path, Pos::Line(line), &t)?;
    Ok(t)
}

/// Reads a poses file: one 3x4 row-major pose (12 numbers) a line.
pub fn read_poses(path: impl AsRef<Path>) -> Result<Vec<Transform>> {
    let path = path.as_ref();
    let mut out = Vec::new();
    for (line, text) in text_lines(path)? {
        let v = numbers(path, line, &text)?;
        out.push(rigid_3x4(path, line, &v, |k| {
            format!("{k} numbers, expected 12 (a 3x4 pose)")
        })?);
    }
    Ok(out)
}

/// The `Tr:` (or `Tr_velo_to_cam:`) line of a calib file, if any.
pub fn read_calib_tr(path: &Path) -> Result<Option<Transform>> {
    for (line, text) in text_lines(path)? {
        let Some((key, rest)) = text.split_once(':') else {
            continue;
        };
        if key.trim() != "Tr" && key.trim() != "Tr_velo_to_cam" {
            continue;
        }
        let v = numbers(path, line, rest)?;
        let t = rigid_3x4(path, line, &v, |k| {
            format!("{key}: {k} numbers, expected 12")
        })?;
        return Ok(Some(t));
    }
    Ok(None)
}

/// Reads a pair list: `seq frame_target frame_source` a line.
pub fn read_pairs(path: impl AsRef<Path>) -> Result<Vec<KittiPairId>> {
    let path = path.as_ref();
    let mut out = Vec::new();
    for (line, text) in text_lines(path)? {
        let [seq, target, source] = indices(path, line, &text)?[..] else {
            return Err(ScanError::BadNumber {
                path: path.to_path_buf(),
                line,
                expected: "`seq frame_target frame_source`",
                token: text,
            });
        };
        out.push(KittiPairId {
            seq,
            target,
            source,
        });
    }
    Ok(out)
}

/// Writes a poses file (the first 3 rows of each transform, 12 numbers a line).
pub fn write_poses(path: impl AsRef<Path>, poses: &[Transform]) -> Result<()> {
    let mut out = String::new();
    for p in poses {
        let mut rows = String::new();
        push_rows(&mut rows, p, 3, " ");
        out.push_str(&rows.trim_end().replace('\n', " "));
        out.push('\n');
    }
    write_file(path.as_ref(), out.as_bytes())
}

/// Writes a pair list (`seq frame_target frame_source`, sequence as two digits).
pub fn write_pairs(path: impl AsRef<Path>, pairs: &[KittiPairId]) -> Result<()> {
    let out: String = pairs
        .iter()
        .map(|p| format!("{:02} {} {}\n", p.seq, p.target, p.source))
        .collect();
    write_file(path.as_ref(), out.as_bytes())
}
