//! Relative-rotation statistics of a benchmark's ground truth (`eval --rotation-stats`):
//! how far apart and about which axes a dataset's pairs turn, to compare a synthetic set
//! with the real one.

use std::path::Path;

use anyhow::Context;
use d3former_common::geometry::rotation_angle_axis;
use d3former_common::io::read_gt_log;
use d3former_common::Transform;
use serde::Serialize;

/// The `T_target_source` of every pair in `root/gt.log` or `root/<scene>/gt.log` (only the
/// scenes listed in `scenes`, when given): no fragment is needed.
pub fn ground_truth_under(root: &Path, scenes: Option<&Path>) -> anyhow::Result<Vec<Transform>> {
    let keep: Option<Vec<String>> = match scenes {
        Some(list) => Some(
            std::fs::read_to_string(list)
                .with_context(|| format!("reading the scene list {}", list.display()))?
                .lines()
                .map(|l| l.trim().to_string())
                .filter(|l| !l.is_empty())
                .collect(),
        ),
        None => None,
    };
    let mut logs = Vec::new();
    if root.join("gt.log").is_file() {
        logs.push(root.join("gt.log"));
    }
    let mut dirs: Vec<_> = std::fs::read_dir(root)
        .with_context(|| format!("reading {}", root.display()))?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .collect();
    dirs.sort();
    for d in dirs {
        let name = d
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        if d.join("gt.log").is_file() && keep.as_ref().is_none_or(|k| k.contains(&name)) {
            logs.push(d.join("gt.log"));
        }
    }
    anyhow::ensure!(
        !logs.is_empty(),
        "{}: no gt.log in it or in its scene folders",
        root.display()
    );
    let mut out = Vec::new();
    for log in logs {
        out.extend(read_gt_log(&log)?.into_iter().map(|p| p.t_target_source));
    }
    Ok(out)
}

/// Angles in degrees; `axis_vertical_*` is `|cos|` of the angle between the rotation axis
/// and the camera's vertical image axis (`y` in the camera frame of 3DMatch fragments):
/// 1 = a pure turn about the image vertical (yaw, for an upright camera), 0 = a tilt.
#[derive(Clone, Debug, Serialize)]
pub struct RotationStats {
    pub pairs: usize,
    pub angle_median_deg: f64,
    pub angle_p90_deg: f64,
    pub angle_max_deg: f64,
    pub axis_vertical_median: f64,
    /// Share of pairs whose axis is within 30 deg of the image vertical.
    pub axis_near_vertical_share: f64,
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

impl RotationStats {
    pub fn of(gts: &[Transform]) -> Self {
        let mut angles = Vec::with_capacity(gts.len());
        let mut vertical = Vec::with_capacity(gts.len());
        for t in gts {
            let (angle, axis) = rotation_angle_axis(t);
            angles.push(angle);
            vertical.push(axis[1].abs());
        }
        angles.sort_by(f64::total_cmp);
        let near = vertical
            .iter()
            .filter(|&&c| c >= 30f64.to_radians().cos())
            .count();
        vertical.sort_by(f64::total_cmp);
        Self {
            pairs: gts.len(),
            angle_median_deg: quantile(&angles, 0.5),
            angle_p90_deg: quantile(&angles, 0.9),
            angle_max_deg: angles.last().copied().unwrap_or(f64::NAN),
            axis_vertical_median: quantile(&vertical, 0.5),
            axis_near_vertical_share: near as f64 / gts.len().max(1) as f64,
        }
    }

    pub fn table_row(&self, name: &str) -> String {
        format!(
            "{name}: {} pairs, angle median {:.1} deg, p90 {:.1} deg, max {:.1} deg; axis |cos| to image vertical median {:.2}, within 30 deg of it {:.0}%",
            self.pairs,
            self.angle_median_deg,
            self.angle_p90_deg,
            self.angle_max_deg,
            self.axis_vertical_median,
            100.0 * self.axis_near_vertical_share
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Unit, UnitQuaternion, Vector3};

    #[test]
    fn yaw_and_tilt_are_told_apart() {
        let turn = |axis: [f64; 3], deg: f64| {
            UnitQuaternion::from_axis_angle(
                &Unit::new_normalize(Vector3::from(axis)),
                deg.to_radians(),
            )
            .to_homogeneous()
        };
        let s = RotationStats::of(&[
            turn([0.0, 1.0, 0.0], 10.0),
            turn([0.0, 1.0, 0.0], 20.0),
            turn([1.0, 0.0, 0.0], 90.0),
        ]);
        assert_eq!(s.pairs, 3);
        assert!((s.angle_median_deg - 20.0).abs() < 1e-9);
        assert!((s.angle_max_deg - 90.0).abs() < 1e-9);
        assert!((s.axis_near_vertical_share - 2.0 / 3.0).abs() < 1e-12);
    }
}
