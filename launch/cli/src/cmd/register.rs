//! `d3former register SOURCE TARGET`: estimate `T_target_source` for one pair.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use d3former_common::io::{read_cloud_with, read_transform, write_ply_rgb, CloudReadOptions};
use d3former_common::metrics::{rre_deg, rte_m};
use d3former_common::{PointCloud, Transform};
use serde_json::json;

use crate::choices::{EstimatorArg, FrontEndArgs, RansacArgs};
use d3former_model::{Method, RegisterOptions, Registrar, Registration, Scene};
use d3former_pipeline::result_fields;

#[derive(clap::Args, Debug)]
pub struct RegisterArgs {
    /// The cloud to move (.ply, .pcd, .bin (KITTI velodyne), .npy, .xyz, .xyzn, .pts, .txt).
    pub source: PathBuf,
    /// The cloud it is registered onto.
    pub target: PathBuf,
    /// Correspondence front end.
    #[arg(long, value_enum, default_value_t = Method::Fpfh)]
    pub method: Method,
    /// Pose estimator.
    #[arg(long, value_enum, default_value_t = EstimatorArg::Ransac)]
    pub estimator: EstimatorArg,
    /// Number of final correspondences. Learned: Table 1's sampling plan (250, 500, 1000,
    /// 2500, 5000; default 5000). FPFH: a seeded random subset of this many of its
    /// correspondences (default: all of them), as `eval --samples` does.
    #[arg(long)]
    pub samples: Option<usize>,
    /// Voxel size in metres (FPFH path); default: 0.05 indoors, 0.3 outdoors.
    #[arg(long)]
    pub voxel_size: Option<f32>,
    /// Thresholds and defaults for this kind of scan; default: detected from the clouds' extent.
    #[arg(long, value_enum)]
    pub scene: Option<Scene>,
    #[command(flatten)]
    pub ransac: RansacArgs,
    /// Ground-truth T_target_source (4x4 text or .npy): adds rre_deg / rte_m to the output.
    /// Never read by the registration itself.
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// Print one JSON object instead of the matrix.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub front_end: FrontEndArgs,
    /// A NaN / infinite point is an error (exit 2) instead of being dropped and counted.
    #[arg(long)]
    pub strict: bool,
    /// Test-time rotation search: register N turned copies of the source (the unturned
    /// one first; directions of a sphere lattice taken to +z, each at 0 and 180 deg about
    /// z) and keep the pose with the most inliers. 1 = off; 48 leaves any rotation within
    /// 33 deg of tilt and 123 deg about z of some copy. N times the matching cost.
    #[arg(long, default_value_t = 1)]
    pub rotations: usize,
    /// Write target (grey) and aligned source (orange) into one binary PLY (missing
    /// folders are created).
    #[arg(long)]
    pub out_aligned: Option<PathBuf>,
}

impl RegisterArgs {
    pub fn options(&self) -> anyhow::Result<RegisterOptions> {
        if let Some(v) = self.voxel_size {
            anyhow::ensure!(
                v.is_finite() && v > 0.0,
                "--voxel-size must be a positive number, got {v}"
            );
        }
        let ransac_iters = self.ransac.iters()?;
        anyhow::ensure!(self.samples != Some(0), "--samples must be at least 1");
        let base = self.front_end.options();
        Ok(RegisterOptions {
            method: self.method,
            estimator: self.estimator.into(),
            scene: self.scene,
            voxel_size_m: self.voxel_size,
            ransac_iters,
            seed: self.ransac.seed,
            samples: self.samples.unwrap_or(base.samples),
            rotations: self.rotations,
            ..base
        })
    }
}

pub fn run(args: RegisterArgs) -> anyhow::Result<()> {
    let opts = args.options()?;
    if let Some(dir) = args
        .out_aligned
        .as_ref()
        .and_then(|p| p.parent())
        .filter(|d| !d.as_os_str().is_empty())
    {
        // Before the registration, so that a folder that cannot be made fails fast.
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating the folder of --out-aligned {}", dir.display()))?;
    }
    let start = Instant::now();
    let source = load(&args.source, args.strict)?;
    let target = load(&args.target, args.strict)?;
    let load_ms = start.elapsed().as_secs_f64() * 1e3;
    // Read GT before registering so that a bad --gt file fails fast (exit 2), but the
    // registration never sees it.
    let t_gt = args.gt.as_ref().map(read_transform).transpose()?;

    let scene = opts.scene_for(&source, &target);
    let fpfh_samples = args.samples.filter(|_| opts.method == Method::Fpfh);
    let reg = Registrar::new(&opts, scene)
        .and_then(|r| r.register(&source, &target, fpfh_samples))
        .with_context(|| format!("{} -> {}", args.source.display(), args.target.display()))?;
    let total_ms = start.elapsed().as_secs_f64() * 1e3;

    if args.json {
        // One JSON object on stdout: the result, or (when writing the PLY fails) the error.
        if let Some(path) = &args.out_aligned {
            write_aligned(path, &source, &target, &reg.result.t_target_source)?;
        }
        println!(
            "{}",
            serde_json::to_string(&json_report(&opts, &reg, load_ms, total_ms, t_gt.as_ref()))?
        );
        return Ok(());
    }
    {
        print_matrix(&reg.result.t_target_source);
        if let Some(r) = &reg.rotation_search {
            eprintln!(
                "rotation search: copy {} of {} (turned {:.1} deg) had the most inliers ({})",
                r.best, r.copies, r.best_turn_deg, r.inliers[r.best]
            );
        }
        if let Some(t_gt) = &t_gt {
            eprintln!(
                "rre_deg {:.4}  rte_m {:.4}",
                rre_deg(&reg.result.t_target_source, t_gt),
                rte_m(&reg.result.t_target_source, t_gt)
            );
        }
    }
    // After printing the matrix: a failed write still leaves the result on screen.
    if let Some(path) = &args.out_aligned {
        write_aligned(path, &source, &target, &reg.result.t_target_source)?;
    }
    Ok(())
}

/// Reads a cloud; NaN / infinite points are dropped with a note on stderr unless `strict`.
fn load(path: &std::path::Path, strict: bool) -> anyhow::Result<PointCloud> {
    let l = read_cloud_with(path, CloudReadOptions { strict })?;
    if l.dropped_non_finite > 0 {
        eprintln!(
            "{}: dropped {} NaN / infinite points ({} kept)",
            path.display(),
            l.dropped_non_finite,
            l.cloud.len()
        );
    }
    Ok(l.cloud)
}

/// The `--json` object (its fields are documented in the README).
pub fn json_report(
    opts: &RegisterOptions,
    reg: &Registration,
    load_ms: f64,
    total_ms: f64,
    t_gt: Option<&Transform>,
) -> serde_json::Value {
    let t = &reg.result.t_target_source;
    let mut timings = serde_json::Map::new();
    timings.insert("load".into(), json!(load_ms));
    for (stage, ms) in &reg.timings.0 {
        timings.insert(stage.clone(), json!(ms));
    }
    timings.insert("total".into(), json!(total_ms));
    let mut out = serde_json::Value::Object(result_fields(
        opts.method.name(),
        opts.estimator.name(),
        &reg.result,
        Some(&reg.fit),
    ));
    out["scene"] = json!(reg.scene);
    // Older name of `correspondences` (the matches the estimator saw), kept for scripts.
    out["num_correspondences"] = json!(reg.correspondences.len());
    out["timings_ms"] = json!(timings);
    if let Some(search) = &reg.rotation_search {
        out["rotation_search"] = json!(search);
    }
    if let Some(t_gt) = t_gt {
        out["rre_deg"] = json!(rre_deg(t, t_gt));
        out["rte_m"] = json!(rte_m(t, t_gt));
    }
    out
}

pub fn matrix_rows(t: &Transform) -> Vec<[f64; 4]> {
    (0..4)
        .map(|r| [t[(r, 0)], t[(r, 1)], t[(r, 2)], t[(r, 3)]])
        .collect()
}

fn print_matrix(t: &Transform) {
    for row in matrix_rows(t) {
        println!("{:.9} {:.9} {:.9} {:.9}", row[0], row[1], row[2], row[3]);
    }
}

fn write_aligned(
    path: &std::path::Path,
    source: &PointCloud,
    target: &PointCloud,
    t: &Transform,
) -> anyhow::Result<()> {
    let aligned = source.transformed(t);
    let mut points = target.points.clone();
    points.extend_from_slice(&aligned.points);
    let mut colors = vec![[160u8, 160, 160]; target.len()];
    colors.extend(std::iter::repeat_n([255u8, 140, 0], aligned.len()));
    write_ply_rgb(path, &PointCloud::new(points), &colors)?;
    Ok(())
}
