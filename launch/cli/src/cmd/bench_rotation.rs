//! `d3former bench rotation SOURCE TARGET --gt T`: registration under the fixed SO(3) sweep.
//!
//! The source is turned about its centroid by each rotation of [`so3_sweep`] (the identity
//! first), the ground truth follows (`T' = T M^-1`), and every method named registers the
//! turned pair. The estimate is mapped back to the unturned source frame (`T_est M`) and a
//! pair counts as registered by the benchmark's own rule: indoors the 3DMatch RMSE (with the
//! information matrix of the source cloud) below 0.2 m, outdoors the KITTI rule (RRE < 5
//! deg, RTE < 2 m).

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use d3former_common::geometry::{centroid, so3_sweep, transform_points, turn_about};
use d3former_common::io::{read_cloud, read_transform};
use d3former_common::metrics::{
    information_matrix, kitti_registered, rmse2, rre_deg, rte_m, RMSE2_THRESHOLD,
};
use d3former_common::Transform;
use serde::Serialize;

use crate::choices::{EstimatorArg, LearnedModelArgs};
use d3former_model::{Method, RegisterOptions, Registrar, Scene};

#[derive(clap::Args, Debug)]
pub struct RotationArgs {
    /// The cloud to turn and register.
    pub source: PathBuf,
    /// The cloud it is registered onto (never turned).
    pub target: PathBuf,
    /// Ground-truth T_target_source (4x4 text or .npy) of the unturned pair.
    #[arg(long)]
    pub gt: PathBuf,
    /// Methods to run, comma-separated.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "fpfh,learned"
    )]
    pub methods: Vec<Method>,
    /// Pose estimator.
    #[arg(long, value_enum, default_value_t = EstimatorArg::Ransac)]
    pub estimator: EstimatorArg,
    /// Thresholds and defaults for this kind of scan; default: detected from the clouds' extent.
    #[arg(long, value_enum)]
    pub scene: Option<Scene>,
    /// RANSAC iterations.
    #[arg(long, default_value_t = 50_000)]
    pub ransac_iters: usize,
    /// Seed of every random choice (RANSAC sampling).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[command(flatten)]
    pub learned: LearnedModelArgs,
    /// Only these rotations of the sweep, by label, separated by `;` (e.g. `identity;x 90;(1,1,1) 135`); default:
    /// all 25.
    #[arg(long, value_delimiter = ';')]
    pub only: Vec<String>,
    /// Test-time rotation search of every registration (`register --rotations`); 1 = off.
    #[arg(long, default_value_t = 1)]
    pub rotations: usize,
    /// Write every row as JSON to this file, or `-` for stdout.
    #[arg(long)]
    pub json: Option<String>,
}

/// One rotation x method.
#[derive(Clone, Debug, Serialize)]
pub struct RotationRow {
    pub rotation: String,
    pub axis: [f64; 3],
    pub angle_deg: f64,
    pub method: String,
    pub registered: bool,
    pub rre_deg: Option<f64>,
    pub rte_m: Option<f64>,
    /// 3DMatch RMSE (m) indoors; null outdoors or without a pose.
    pub rmse_m: Option<f64>,
    pub time_ms: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

pub fn run(args: RotationArgs) -> anyhow::Result<()> {
    let source = read_cloud(&args.source)?;
    let target = read_cloud(&args.target)?;
    let t_gt = read_transform(&args.gt)?;
    let scene = args
        .scene
        .unwrap_or_else(|| Scene::detect(&source, &target));
    let mut sweep = so3_sweep();
    if !args.only.is_empty() {
        let labels: Vec<String> = sweep.iter().map(|r| r.label.clone()).collect();
        if let Some(bad) = args.only.iter().find(|l| !labels.contains(l)) {
            anyhow::bail!(
                "--only: no rotation {bad:?} in the sweep (there are: {})",
                labels.join(", ")
            );
        }
        sweep.retain(|r| args.only.contains(&r.label));
    }
    let center = centroid(&source.points);
    let info = information_matrix(&source.points);
    let mut rows = Vec::new();
    for &method in &args.methods {
        let opts = RegisterOptions {
            method,
            estimator: args.estimator.into(),
            scene: Some(scene),
            voxel_size_m: None,
            ransac_iters: args.ransac_iters,
            seed: args.seed,
            model: args.learned.model.clone(),
            preset: args.learned.preset.clone(),
            samples: 5000,
            rotations: args.rotations,
            ..RegisterOptions::default()
        };
        let registrar = Registrar::new(&opts, scene)?;
        let tgt = registrar
            .describe(&target)
            .with_context(|| args.target.display().to_string())?;
        for rot in &sweep {
            let start = Instant::now();
            let m = turn_about(&rot.rotation, &center);
            let mut turned = source.clone();
            transform_points(&m, &mut turned.points);
            let est: anyhow::Result<Transform> = if args.rotations > 1 {
                registrar
                    .register(&turned, &target, None)
                    .map(|r| r.result.t_target_source)
            } else {
                registrar
                    .describe(&turned)
                    .and_then(|src| registrar.correspond(&src, &tgt))
                    .and_then(|corr| registrar.estimate(&corr))
                    .map(|r| r.t_target_source)
            };
            let time_ms = start.elapsed().as_secs_f64() * 1e3;
            let mut row = RotationRow {
                rotation: rot.label.clone(),
                axis: rot.axis,
                angle_deg: rot.angle_deg,
                method: method.name().to_string(),
                registered: false,
                rre_deg: None,
                rte_m: None,
                rmse_m: None,
                time_ms,
                error: None,
            };
            match est {
                Ok(t_turned) => {
                    // Scored in the unturned frame: the same physical estimate as `T_est M`.
                    let t = t_turned * m;
                    row.rre_deg = Some(rre_deg(&t, &t_gt));
                    row.rte_m = Some(rte_m(&t, &t_gt));
                    row.registered = match scene {
                        Scene::Outdoor => kitti_registered(&t, &t_gt),
                        Scene::Indoor => {
                            let e2 = rmse2(&t, &t_gt, &info);
                            row.rmse_m = Some(e2.sqrt());
                            e2 < RMSE2_THRESHOLD
                        }
                    };
                }
                Err(e) => row.error = Some(format!("{e:#}")),
            }
            rows.push(row);
        }
    }
    print_table(
        &rows,
        &args
            .methods
            .iter()
            .map(|m| m.name().to_string())
            .collect::<Vec<_>>(),
        &sweep.iter().map(|r| r.label.clone()).collect::<Vec<_>>(),
    );
    if let Some(dest) = &args.json {
        let text = serde_json::to_string_pretty(&rows)?;
        if dest == "-" {
            println!("{text}");
        } else {
            std::fs::write(dest, text + "\n").with_context(|| format!("writing {dest}"))?;
        }
    }
    Ok(())
}

fn print_table(rows: &[RotationRow], methods: &[String], labels: &[String]) {
    let mut out = std::io::stderr().lock();
    let mut head = format!("{:<16}", "rotation");
    for m in methods {
        head += &format!(
            " | {:>8} {:>8} {:>8} {:>4}",
            format!("{m} RRE"),
            "RTE m",
            "ms",
            "reg"
        );
    }
    let _ = writeln!(out, "{head}");
    for label in labels {
        let mut line = format!("{label:<16}");
        for m in methods {
            match rows.iter().find(|r| &r.rotation == label && &r.method == m) {
                Some(r) => {
                    let f =
                        |x: Option<f64>| x.map(|v| format!("{v:.3}")).unwrap_or_else(|| "-".into());
                    line += &format!(
                        " | {:>8} {:>8} {:>8.0} {:>4}",
                        f(r.rre_deg),
                        f(r.rte_m),
                        r.time_ms,
                        if r.registered { "yes" } else { "no" }
                    );
                }
                None => line += &format!(" | {:>32}", ""),
            }
        }
        let _ = writeln!(out, "{line}");
    }
    for m in methods {
        let of: Vec<&RotationRow> = rows.iter().filter(|r| &r.method == m).collect();
        let reg = of.iter().filter(|r| r.registered).count();
        let _ = writeln!(out, "{m}: registered {reg} / {} rotations", of.len());
    }
}
