//! 3DMatch benchmark files: `gt.log`, `gt.info`, `gt_overlap.log`.
//!
//! `gt.log`: per pair a line `i j n` (target i, source j, n fragments in the
//! scene) and the 4x4 `T_target_source` (maps fragment j into fragment i).
//! `gt.info`: the same header and the 6x6 information matrix.
//! `gt_overlap.log`: one line `i,j,overlap` per pair of the scene (i < j).

use super::write_text;
use crate::error::Result;
use d3former_common::Transform;
use nalgebra::Matrix6;
use std::fmt::Write as _;
use std::path::Path;

/// One benchmark pair.
#[derive(Clone, Debug, PartialEq)]
pub struct GtPair {
    pub target: usize,
    pub source: usize,
    pub num_fragments: usize,
    pub t_target_source: Transform,
    pub info: Matrix6<f64>,
    pub overlap: f64,
}

fn header(s: &mut String, p: &GtPair) {
    let _ = writeln!(s, "{}\t {}\t {}\t", p.target, p.source, p.num_fragments);
}

fn row(s: &mut String, vals: impl Iterator<Item = f64>) {
    let line: Vec<String> = vals.map(|v| format!("{v:.8e}")).collect();
    let _ = writeln!(s, " {}\t", line.join("\t "));
}

pub fn write_gt_log(path: &Path, pairs: &[GtPair]) -> Result<()> {
    let mut s = String::new();
    for p in pairs {
        header(&mut s, p);
        for r in 0..4 {
            row(&mut s, (0..4).map(|c| p.t_target_source[(r, c)]));
        }
    }
    write_text(path, &s)
}

pub fn write_gt_info(path: &Path, pairs: &[GtPair]) -> Result<()> {
    let mut s = String::new();
    for p in pairs {
        header(&mut s, p);
        for r in 0..6 {
            row(&mut s, (0..6).map(|c| p.info[(r, c)]));
        }
    }
    write_text(path, &s)
}

/// `(target, source, overlap)` lines, as the official `gt_overlap.log`.
pub fn write_gt_overlap(path: &Path, overlaps: &[(usize, usize, f64)]) -> Result<()> {
    let mut s = String::new();
    for (i, j, o) in overlaps {
        let _ = writeln!(s, "{i},{j},{o:.4}");
    }
    write_text(path, &s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gt_log_layout_matches_the_official_files() {
        let dir = tempfile::tempdir().unwrap();
        let mut t = Transform::identity();
        t[(0, 3)] = -0.115576939;
        let p = GtPair { target: 0, source: 2, num_fragments: 60, t_target_source: t, info: Matrix6::identity() * 5000.0, overlap: 0.46 };
        let log = dir.path().join("gt.log");
        write_gt_log(&log, &[p.clone()]).unwrap();
        let text = std::fs::read_to_string(&log).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 5);
        assert_eq!(lines[0].split_whitespace().collect::<Vec<_>>(), ["0", "2", "60"]);
        let first: Vec<f64> = lines[1].split_whitespace().map(|v| v.parse().unwrap()).collect();
        assert_eq!(first, [1.0, 0.0, 0.0, -0.115576939]);
        write_gt_info(&dir.path().join("gt.info"), &[p]).unwrap();
        let info = std::fs::read_to_string(dir.path().join("gt.info")).unwrap();
        assert_eq!(info.lines().count(), 7);
        write_gt_overlap(&dir.path().join("o.log"), &[(0, 1, 0.80174)]).unwrap();
        assert_eq!(std::fs::read_to_string(dir.path().join("o.log")).unwrap(), "0,1,0.8017\n");
    }
}
