//! The accumulated trajectory of a scan stream, as odometry tools write it (KISS-ICP's
//! `*_poses_kitti.txt` / `*_poses_tum.txt`): the first scan at the identity, scan `i + 1` at
//! `pose_i * T_i,i+1` (`T_target_source` of pair `i`), one pose per scan.
//!
//! KITTI: 12 numbers a line (the 3x4 `[R | t]`, row-major), nothing else, so line `k` is scan
//! `k` for every KITTI reader. TUM: `timestamp tx ty tz qx qy qz qw` (seconds: the MCAP log
//! time, or the scan index for files). A failed pair is never skipped silently: its source
//! scan keeps the previous scan's pose (as if it had not moved), a `#` comment line in the
//! TUM file says which pair failed and why (TUM readers skip `#` lines), and the launcher
//! prints it.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use d3former_common::Transform;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion};
use serde_json::Value;

use super::results::parse_transform;
use super::spec::Plan;

/// Poses per cloud of the plan (`None`: a cloud no pair reached) and the failed pairs.
#[derive(Clone, Debug, Default)]
pub struct Trajectory {
    pub poses: Vec<Option<Transform>>,
    /// `(pair, source cloud, why)` of each pair without a transform.
    pub failed: Vec<(usize, usize, String)>,
}

/// Chains the pairs' transforms from `results.jsonl`.
pub fn accumulate(plan: &Plan, results: &Path) -> anyhow::Result<Trajectory> {
    let text =
        std::fs::read_to_string(results).with_context(|| format!("read {}", results.display()))?;
    let mut by_pair: BTreeMap<u64, Result<Transform, String>> = BTreeMap::new();
    for line in text.lines() {
        let Ok(v) = serde_json::from_str::<Value>(line) else {
            continue;
        };
        if v.get("unplanned").is_some() {
            continue;
        }
        let Some(pair) = v.get("pair").and_then(Value::as_u64) else {
            continue;
        };
        let entry = match (
            v.get("error").and_then(Value::as_str),
            v.get("T_target_source").and_then(parse_transform),
        ) {
            (Some(e), _) => Err(e.to_string()),
            (None, Some(t)) => Ok(t),
            (None, None) => Err("no T_target_source in its line".to_string()),
        };
        by_pair.entry(pair).or_insert(entry);
    }
    let mut traj = Trajectory {
        poses: vec![None; plan.clouds.len()],
        failed: Vec::new(),
    };
    for (i, p) in plan.pairs.iter().enumerate() {
        let base = *traj.poses[p.target].get_or_insert_with(Transform::identity);
        let pose = match by_pair.get(&(i as u64)) {
            Some(Ok(t)) => base * t,
            Some(Err(e)) => {
                traj.failed.push((i, p.source, e.clone()));
                base
            }
            None => {
                traj.failed
                    .push((i, p.source, "no result line".to_string()));
                base
            }
        };
        traj.poses[p.source] = Some(pose);
    }
    Ok(traj)
}

/// The scans in stream order that have a pose.
fn posed(traj: &Trajectory) -> impl Iterator<Item = (usize, &Transform)> {
    traj.poses
        .iter()
        .enumerate()
        .filter_map(|(i, p)| p.as_ref().map(|p| (i, p)))
}

/// KITTI odometry poses: `r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz` a line.
pub fn kitti_text(traj: &Trajectory) -> String {
    let mut out = String::new();
    for (_, t) in posed(traj) {
        let v: Vec<String> = (0..3)
            .flat_map(|r| (0..4).map(move |c| (r, c)))
            .map(|(r, c)| format!("{:e}", t[(r, c)]))
            .collect();
        out.push_str(&v.join(" "));
        out.push('\n');
    }
    out
}

/// TUM poses: `timestamp tx ty tz qx qy qz qw`, `#` lines for failed pairs.
pub fn tum_text(plan: &Plan, traj: &Trajectory) -> String {
    let mut out = String::from("# timestamp tx ty tz qx qy qz qw\n");
    for (i, t) in posed(traj) {
        for (pair, _, why) in traj.failed.iter().filter(|f| f.1 == i) {
            let p = &plan.pairs[*pair];
            let _ = writeln!(
                out,
                "# pair {pair} ({} -> {}) failed: {}; this pose is the previous scan's",
                plan.clouds[p.source].name,
                plan.clouds[p.target].name,
                why.replace('\n', " ")
            );
        }
        let secs = match plan.clouds[i].stamp_ns {
            Some(ns) => format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000),
            None => format!("{i}"),
        };
        let r = Matrix3::from_fn(|a, b| t[(a, b)]);
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
        let _ = writeln!(
            out,
            "{secs} {:e} {:e} {:e} {:e} {:e} {:e} {:e}",
            t[(0, 3)],
            t[(1, 3)],
            t[(2, 3)],
            q.i,
            q.j,
            q.k,
            q.w
        );
    }
    out
}

/// Writes both files; returns the trajectory (the caller reports failures).
pub fn write_trajectory(
    plan: &Plan,
    results: &Path,
    kitti: &Path,
    tum: &Path,
) -> anyhow::Result<Trajectory> {
    let traj = accumulate(plan, results)?;
    std::fs::write(kitti, kitti_text(&traj))
        .with_context(|| format!("write {}", kitti.display()))?;
    std::fs::write(tum, tum_text(plan, &traj))
        .with_context(|| format!("write {}", tum.display()))?;
    Ok(traj)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::{CloudRef, CloudSource, PairRef};

    #[test]
    fn poses_chain_the_pair_transforms_and_a_failed_pair_holds_the_pose() {
        let clouds = (0..4)
            .map(|i| CloudRef {
                name: format!("s{i}"),
                source: CloudSource::File(format!("s{i}.ply").into()),
                stamp_ns: None,
            })
            .collect();
        let pairs = (1..4)
            .map(|i| PairRef {
                scene: "x".into(),
                target: i - 1,
                source: i,
            })
            .collect();
        let plan = Plan {
            clouds,
            pairs,
            stream: true,
            strict: false,
        };
        let mut step = Transform::identity();
        step[(0, 3)] = 1.0;
        let rows = crate::results::transform_rows(&step);
        let text = format!(
            "{}\n{}\n{}\n",
            serde_json::json!({"pair": 0, "T_target_source": rows}),
            serde_json::json!({"pair": 1, "error": "registration failed: too few"}),
            serde_json::json!({"pair": 2, "T_target_source": rows}),
        );
        let dir = tempfile::tempdir().unwrap();
        let results = dir.path().join("results.jsonl");
        std::fs::write(&results, text).unwrap();
        let traj = accumulate(&plan, &results).unwrap();
        let x: Vec<f64> = traj.poses.iter().map(|p| p.unwrap()[(0, 3)]).collect();
        assert_eq!(x, [0.0, 1.0, 1.0, 2.0]);
        assert_eq!(traj.failed.len(), 1);
        assert_eq!(kitti_text(&traj).lines().count(), 4);
        let tum = tum_text(&plan, &traj);
        assert_eq!(tum.lines().filter(|l| !l.starts_with('#')).count(), 4);
        assert!(
            tum.contains("# pair 1 (s2 -> s1) failed: registration failed: too few"),
            "{tum}"
        );
    }
}
