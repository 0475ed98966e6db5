//! The indoor dataset in the 3DMatch layout:
//!
//! ```text
//! DIR/fragments/<scene>/cloud_bin_<i>.ply
//! DIR/3dmatch/<scene>/{gt.log, gt.info, gt_overlap.log, cloud_bin_<i>.ply}    overlap in (0.3, 1]
//! DIR/3dlomatch/<scene>/{gt.log, gt.info, gt_overlap.log, cloud_bin_<i>.ply}  overlap in [0.1, 0.3]
//! DIR/splits/{train,val,test}.txt                                              scene names
//! DIR/synth.json                                                               the configuration
//! ```
//!
//! Fragments in the benchmark folders are relative symlinks (or copies).

use super::fragment::{render_fragment, Fragment, FragmentConfig};
use super::scene::{build_scene, IndoorSceneConfig};
use super::trajectory::{plan, TrajectoryConfig};
use crate::error::{Result, SynthError};
use crate::overlap::{info_matrix, overlapping_points, OVERLAP_RADIUS_M};
use crate::split::{assign, Split, SplitConfig};
use crate::write::{create_dir, scan, write_text};
use d3former_common::geometry::KdTree3;
use d3former_common::io::{write_gt_info, write_gt_log, write_gt_overlap, write_ply, GtPair};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The whole indoor dataset. Defaults: 64 scenes x 16 fragments (about 1000
/// fragments, a few thousand pairs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct IndoorConfig {
    pub seed: u64,
    pub scenes: usize,
    pub fragments_per_scene: usize,
    pub fragment: FragmentConfig,
    pub scene: IndoorSceneConfig,
    pub trajectory: TrajectoryConfig,
    pub split: SplitConfig,
    /// Pairs above this overlap go to 3DMatch (0.3) ...
    pub match_min_overlap: f64,
    /// ... pairs from this up to `match_min_overlap` to 3DLoMatch (0.1).
    pub lomatch_min_overlap: f64,
    /// Copy fragments into the benchmark folders instead of symlinking (false).
    pub copy_fragments: bool,
}

impl Default for IndoorConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            scenes: 64,
            fragments_per_scene: 16,
            fragment: FragmentConfig::default(),
            scene: IndoorSceneConfig::default(),
            trajectory: TrajectoryConfig::default(),
            split: SplitConfig::default(),
            match_min_overlap: 0.3,
            lomatch_min_overlap: 0.1,
            copy_fragments: false,
        }
    }
}

/// What was written.
#[derive(Clone, Debug, Default, Serialize)]
pub struct IndoorSummary {
    pub scenes: usize,
    pub fragments: usize,
    /// Points of every fragment, scene-major.
    pub points_per_fragment: Vec<usize>,
    /// Overlap of every pair (i < j) of every scene.
    pub overlaps: Vec<f64>,
    pub pairs_3dmatch: usize,
    pub pairs_3dlomatch: usize,
}

/// Name of scene `i`.
pub fn scene_name(i: usize) -> String {
    format!("synth-indoor-{i:04}")
}

/// Generates the dataset into `out`; `progress(n)` is called with each
/// finished fragment count increment (from worker threads).
pub fn generate_indoor(
    out: &Path,
    cfg: &IndoorConfig,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<IndoorSummary> {
    if cfg.scenes == 0 || cfg.fragments_per_scene < 2 {
        return Err(SynthError::Config(
            "need at least 1 scene and 2 fragments per scene".into(),
        ));
    }
    create_dir(out)?;
    let json = serde_json::to_string_pretty(cfg).map_err(|e| SynthError::Config(e.to_string()))?;
    write_text(&out.join("synth.json"), &json)?;
    let per_scene: Vec<SceneResult> = (0..cfg.scenes)
        .into_par_iter()
        .map(|s| generate_scene(out, cfg, s, progress))
        .collect::<Result<_>>()?;
    let splits = assign(cfg.seed, cfg.scenes, &cfg.split);
    create_dir(&out.join("splits"))?;
    for (which, file) in [
        (Split::Train, "train.txt"),
        (Split::Val, "val.txt"),
        (Split::Test, "test.txt"),
    ] {
        let names: String = (0..cfg.scenes)
            .filter(|&s| splits[s] == which)
            .map(|s| scene_name(s) + "\n")
            .collect();
        write_text(&out.join("splits").join(file), &names)?;
    }
    let mut sum = IndoorSummary {
        scenes: cfg.scenes,
        ..Default::default()
    };
    for r in per_scene {
        sum.fragments += r.points.len();
        sum.points_per_fragment.extend(r.points);
        sum.overlaps.extend(r.overlaps);
        sum.pairs_3dmatch += r.n_match;
        sum.pairs_3dlomatch += r.n_lomatch;
    }
    Ok(sum)
}

struct SceneResult {
    points: Vec<usize>,
    overlaps: Vec<f64>,
    n_match: usize,
    n_lomatch: usize,
}

fn generate_scene(
    out: &Path,
    cfg: &IndoorConfig,
    s: usize,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<SceneResult> {
    let name = scene_name(s);
    let k = cfg.fragments_per_scene;
    let scene = build_scene(cfg.seed, s as u64, &cfg.scene);
    let traj = plan(
        &scene,
        cfg.seed,
        s as u64,
        k as f32 * cfg.fragment.length_m,
        &cfg.trajectory,
    );
    let frag_dir = out.join("fragments").join(&name);
    create_dir(&frag_dir)?;
    let frags: Vec<Fragment> = (0..k)
        .into_par_iter()
        .map(|f| {
            let frag = render_fragment(&scene, &traj, cfg.seed, s as u64, f as u64, &cfg.fragment)?;
            let path = frag_dir.join(format!("cloud_bin_{f}.ply"));
            write_ply(&path, &frag.cloud).map_err(scan(&path))?;
            progress(1);
            Ok(frag)
        })
        .collect::<Result<_>>()?;
    let trees: Vec<KdTree3> = frags
        .par_iter()
        .map(|f| KdTree3::new(&f.cloud.points))
        .collect::<std::result::Result<_, _>>()?;
    let ij: Vec<(usize, usize)> = (0..k)
        .flat_map(|i| (i + 1..k).map(move |j| (i, j)))
        .collect();
    let pairs: Vec<GtPair> = ij
        .par_iter()
        .map(|&(i, j)| {
            let t = (frags[i].pose.inverse() * frags[j].pose).to_homogeneous();
            let ov = overlapping_points(&trees[i], &frags[j].cloud.points, &t, OVERLAP_RADIUS_M);
            let overlap = if frags[j].cloud.is_empty() {
                0.0
            } else {
                ov.len() as f64 / frags[j].cloud.len() as f64
            };
            GtPair {
                target: i,
                source: j,
                num_fragments: k,
                t_target_source: t,
                info: Some(info_matrix(&ov)),
                overlap: Some(overlap),
            }
        })
        .collect();
    let ov = |p: &GtPair| p.overlap.unwrap_or(0.0);
    let hi: Vec<GtPair> = pairs
        .iter()
        .filter(|p| ov(p) > cfg.match_min_overlap)
        .cloned()
        .collect();
    let lo: Vec<GtPair> = pairs
        .iter()
        .filter(|p| ov(p) >= cfg.lomatch_min_overlap && ov(p) <= cfg.match_min_overlap)
        .cloned()
        .collect();
    for (bench, list) in [("3dmatch", &hi), ("3dlomatch", &lo)] {
        let dir = out.join(bench).join(&name);
        create_dir(&dir)?;
        let (log, info, overlap) = (
            dir.join("gt.log"),
            dir.join("gt.info"),
            dir.join("gt_overlap.log"),
        );
        write_gt_log(&log, list).map_err(scan(&log))?;
        write_gt_info(&info, list).map_err(scan(&info))?;
        // Every pair of the scene, as the official gt_overlap.log.
        write_gt_overlap(&overlap, &pairs).map_err(scan(&overlap))?;
        for f in 0..k {
            link_fragment(&frag_dir, &dir, &name, f, cfg.copy_fragments)?;
        }
    }
    Ok(SceneResult {
        points: frags.iter().map(|f| f.cloud.len()).collect(),
        overlaps: pairs.iter().map(ov).collect(),
        n_match: hi.len(),
        n_lomatch: lo.len(),
    })
}

fn link_fragment(frag_dir: &Path, dir: &Path, scene: &str, f: usize, copy: bool) -> Result<()> {
    let file = format!("cloud_bin_{f}.ply");
    let dst = dir.join(&file);
    if dst.symlink_metadata().is_ok() {
        std::fs::remove_file(&dst).map_err(|e| SynthError::io(&dst, e))?;
    }
    #[cfg(unix)]
    if !copy {
        let rel = Path::new("../../fragments").join(scene).join(&file);
        return std::os::unix::fs::symlink(&rel, &dst).map_err(|e| SynthError::io(&dst, e));
    }
    let _ = scene;
    std::fs::copy(frag_dir.join(&file), &dst)
        .map(|_| ())
        .map_err(|e| SynthError::io(&dst, e))
}
