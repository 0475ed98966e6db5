//! The outdoor dataset in the KITTI odometry layout:
//!
//! ```text
//! DIR/sequences/<NN>/velodyne/<NNNNNN>.bin   x y z intensity (f32 LE), sensor frame
//! DIR/poses/<NN>.txt                         LiDAR pose in the world of the first sweep (3x4 per line)
//! DIR/pairs_{train,val,test}.txt             `NN frame_target frame_source`, at most 10 m apart
//! DIR/synth.json                             the configuration
//! ```
//!
//! There is no calib file: poses are LiDAR poses (`T_world_lidar`), so a pair's
//! ground truth is `T_target_source = pose[target]^-1 * pose[source]`.

use super::street::{build_street, Street, StreetConfig};
use super::vehicle::sweep;
use crate::error::{Result, SynthError};
use crate::sensor::{Lidar, LidarConfig};
use crate::split::{assign, Split, SplitConfig};
use crate::write::{create_dir, scan, write_text};
use d3former_common::io::{write_pairs, write_poses};
use d3former_common::io::{write_velodyne, KittiPairId};
use d3former_common::{PointCloud, Transform};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Defaults: 6 sequences of 150 sweeps, one sweep per metre.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct OutdoorConfig {
    pub seed: u64,
    pub sequences: usize,
    pub frames_per_sequence: usize,
    /// Distance driven between sweeps (1.0 m, KITTI at 36 km/h).
    pub frame_spacing_m: f32,
    /// A pair target every this many frames (5) ...
    pub pair_stride: usize,
    /// ... with the farthest later frame at most this far away (10 m) ...
    pub max_pair_distance_m: f64,
    /// ... if that one is at least this far (5 m; near pairs are trivial).
    pub min_pair_distance_m: f64,
    pub lidar: LidarConfig,
    pub street: StreetConfig,
    pub split: SplitConfig,
}

impl Default for OutdoorConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            sequences: 6,
            frames_per_sequence: 150,
            frame_spacing_m: 1.0,
            pair_stride: 5,
            max_pair_distance_m: 10.0,
            min_pair_distance_m: 5.0,
            lidar: LidarConfig::default(),
            street: StreetConfig::default(),
            split: SplitConfig::default(),
        }
    }
}

/// What was written.
#[derive(Clone, Debug, Default, Serialize)]
pub struct OutdoorSummary {
    pub sequences: usize,
    pub sweeps: usize,
    pub points_per_sweep: Vec<usize>,
    /// (sequence, target, source, distance m) of every pair.
    pub pairs: Vec<(usize, usize, usize, f64)>,
}

/// Generates the dataset into `out`; `progress(1)` after each sweep.
pub fn generate_outdoor(
    out: &Path,
    cfg: &OutdoorConfig,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<OutdoorSummary> {
    if cfg.sequences == 0
        || cfg.sequences > 100
        || cfg.frames_per_sequence < 2
        || cfg.frames_per_sequence > 1_000_000
    {
        return Err(SynthError::Config(
            "need 1-100 sequences of 2-1000000 frames".into(),
        ));
    }
    create_dir(out)?;
    let json = serde_json::to_string_pretty(cfg).map_err(|e| SynthError::Config(e.to_string()))?;
    write_text(&out.join("synth.json"), &json)?;
    create_dir(&out.join("poses"))?;
    let length = cfg.frames_per_sequence as f32 * cfg.frame_spacing_m;
    let streets: Vec<Street> = (0..cfg.sequences)
        .into_par_iter()
        .map(|q| build_street(cfg.seed, q as u64, length, &cfg.street))
        .collect();
    let lidar = Lidar::new(cfg.lidar.clone());
    for q in 0..cfg.sequences {
        create_dir(&out.join(format!("sequences/{q:02}/velodyne")))?;
    }
    let jobs: Vec<(usize, usize)> = (0..cfg.sequences)
        .flat_map(|q| (0..cfg.frames_per_sequence).map(move |f| (q, f)))
        .collect();
    let done: Vec<(Transform, usize)> = jobs
        .par_iter()
        .map(|&(q, f)| {
            let (pose, pts) = sweep(
                &streets[q],
                &lidar,
                cfg.seed,
                q as u64,
                f as u64,
                f as f32 * cfg.frame_spacing_m,
            );
            let path = out.join(format!("sequences/{q:02}/velodyne/{f:06}.bin"));
            let cloud = PointCloud::new(pts.iter().map(|p| p.xyz).collect());
            let intensity: Vec<f32> = pts.iter().map(|p| p.intensity).collect();
            write_velodyne(&path, &cloud, Some(&intensity)).map_err(scan(&path))?;
            progress(1);
            Ok((pose.to_homogeneous(), pts.len()))
        })
        .collect::<Result<_>>()?;
    let splits = assign(cfg.seed, cfg.sequences, &cfg.split);
    let mut sum = OutdoorSummary {
        sequences: cfg.sequences,
        sweeps: jobs.len(),
        ..Default::default()
    };
    let mut lists: [Vec<KittiPairId>; 3] = Default::default();
    for q in 0..cfg.sequences {
        let rows = &done[q * cfg.frames_per_sequence..(q + 1) * cfg.frames_per_sequence];
        let first_inv = rows[0].0.try_inverse().unwrap_or_else(Transform::identity);
        let poses: Vec<Transform> = rows.iter().map(|(t, _)| first_inv * t).collect();
        let path = out.join(format!("poses/{q:02}.txt"));
        write_poses(&path, &poses).map_err(scan(&path))?;
        sum.points_per_sweep.extend(rows.iter().map(|r| r.1));
        let list = match splits[q] {
            Split::Train => &mut lists[0],
            Split::Val => &mut lists[1],
            Split::Test => &mut lists[2],
        };
        for (t, j, d) in select_pairs(
            &poses,
            cfg.pair_stride,
            cfg.min_pair_distance_m,
            cfg.max_pair_distance_m,
        ) {
            list.push(KittiPairId {
                seq: q,
                target: t,
                source: j,
            });
            sum.pairs.push((q, t, j, d));
        }
    }
    for (list, name) in lists
        .iter()
        .zip(["pairs_train.txt", "pairs_val.txt", "pairs_test.txt"])
    {
        let path = out.join(name);
        write_pairs(&path, list).map_err(scan(&path))?;
    }
    Ok(sum)
}

/// For every `stride`-th frame, the farthest later frame within `max_m`
/// (sensor positions), kept if at least `min_m` away: `(target, source, distance)`.
pub fn select_pairs(
    poses: &[Transform],
    stride: usize,
    min_m: f64,
    max_m: f64,
) -> Vec<(usize, usize, f64)> {
    let pos = |i: usize| poses[i].fixed_view::<3, 1>(0, 3).into_owned();
    let mut out = Vec::new();
    for t in (0..poses.len()).step_by(stride.max(1)) {
        let best = (t + 1..poses.len())
            .take_while(|&j| (pos(j) - pos(t)).norm() <= max_m)
            .last();
        if let Some(j) = best.filter(|&j| (pos(j) - pos(t)).norm() >= min_m) {
            out.push((t, j, (pos(j) - pos(t)).norm()));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_are_at_most_ten_metres_apart() {
        let poses: Vec<Transform> = (0..30)
            .map(|i| {
                let mut t = Transform::identity();
                t[(0, 3)] = i as f64 * 1.1;
                t
            })
            .collect();
        let pairs = select_pairs(&poses, 5, 5.0, 10.0);
        assert_eq!((pairs[0].0, pairs[0].1), (0, 9));
        assert!((pairs[0].2 - 9.9).abs() < 1e-9);
        assert!(pairs.iter().all(|p| p.2 <= 10.0 && p.2 >= 5.0 && p.1 > p.0));
        // Targets 0, 5, 10, 15, 20 have a partner >= 5 m on; 25 only 4.4 m.
        assert_eq!(
            pairs.iter().map(|p| p.0).collect::<Vec<_>>(),
            [0, 5, 10, 15, 20]
        );
    }
}
