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
use d3former_common::metrics::information_matrix;
use d3former_common::Transform;
use serde::Serialize;

use super::eval::PoseScore;
use super::output::write_json;
use crate::choices::{EstimatorArg, LearnedModelArgs, RansacArgs};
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
    #[command(flatten)]
    pub ransac: RansacArgs,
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
    let outdoor = scene == Scene::Outdoor;
    let mut rows = Vec::new();
    for &method in &args.methods {
        let opts = RegisterOptions {
            method,
            estimator: args.estimator.into(),
            scene: Some(scene),
            ransac_iters: args.ransac.ransac_iters,
            seed: args.ransac.seed,
            rotations: args.rotations,
            ..args.learned.options()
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
            let (score, error) = match est {
                // Scored in the unturned frame: the same physical estimate as `T_est M`.
                Ok(t_turned) => (PoseScore::of(&(t_turned * m), &t_gt, &info, outdoor), None),
                Err(e) => (PoseScore::default(), Some(format!("{e:#}"))),
            };
            rows.push(RotationRow {
                rotation: rot.label.clone(),
                axis: rot.axis,
                angle_deg: rot.angle_deg,
                method: method.name().to_string(),
                registered: score.registered,
                rre_deg: score.rre_deg,
                rte_m: score.rte_m,
                rmse_m: score.rmse2.map(f64::sqrt),
                time_ms,
                error,
            });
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
        write_json(dest, &rows)?;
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
