//! `d3former demo`: a generated indoor pair through the full multi-process pipeline; prints
//! the pose error against the generator's ground truth and the per-stage table.

use std::path::PathBuf;

use anyhow::Context;
use d3former_common::io::write_npy_cloud;
use d3former_common::metrics::{rre_deg, rte_m};

use crate::choices::LearnedModelArgs;
use d3former_model::Method;
use d3former_pipeline::{
    launch, logging_is_quiet, parse_transform, LaunchRequest, Mode, PipelineConfig,
};

#[derive(clap::Args, Debug)]
pub struct DemoArgs {
    /// Seed of the generated scene.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Where the pair, results.jsonl and trace.json go, kept afterwards (default: a temp
    /// folder, removed when the demo ends).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Overwrite the results of an earlier demo in --out.
    #[arg(long)]
    pub force: bool,
    /// RANSAC iterations.
    #[arg(long, default_value_t = 50_000)]
    pub ransac_iters: usize,
    /// Correspondence front end (learned: backbone -> fedl -> rkdl processes).
    #[arg(long, value_enum, default_value_t = Method::Fpfh)]
    pub method: Method,
    #[command(flatten)]
    pub learned: LearnedModelArgs,
}

pub fn run(args: DemoArgs) -> anyhow::Result<()> {
    // Without --out everything goes to a temp folder that is removed on return (also on error).
    let temp = match &args.out {
        Some(_) => None,
        None => Some(
            tempfile::Builder::new()
                .prefix("d3former-demo-")
                .tempdir()
                .context("create a temp folder")?,
        ),
    };
    let out = temp.as_ref().map_or_else(
        || args.out.clone().unwrap_or_default(),
        |t| t.path().to_path_buf(),
    );
    let pair_dir = out.join("pair");
    std::fs::create_dir_all(&pair_dir).with_context(|| format!("create {}", pair_dir.display()))?;
    let t0 = std::time::Instant::now();
    let pair = d3former_synth::generate_pair(args.seed).context("generate the synthetic pair")?;
    println!(
        "generated indoor pair (seed {}): target {} points, source {} points, overlap {:.0}% ({:.2} s)",
        args.seed,
        pair.target.len(),
        pair.source.len(),
        pair.overlap * 100.0,
        t0.elapsed().as_secs_f64()
    );
    write_npy_cloud(&pair_dir.join("target.npy"), &pair.target)?;
    write_npy_cloud(&pair_dir.join("source.npy"), &pair.source)?;
    let config = PipelineConfig {
        method: args.method,
        ransac_iters: args.ransac_iters,
        model: args
            .learned
            .model
            .as_ref()
            .map(|m| m.to_string_lossy().into_owned()),
        preset: args.learned.preset.clone(),
        ..PipelineConfig::default()
    };
    let chain = if args.method == Method::Learned {
        "backbone -> fedl -> rkdl"
    } else {
        "describe -> match"
    };
    let req = LaunchRequest {
        config,
        input: pair_dir,
        output: out.clone(),
        mode: Mode::Lossless,
        trace: Some(out.join("trace.json")),
        kitti_split: "test".into(),
        inputs: Default::default(),
        force: args.force,
        progress: !logging_is_quiet(),
    };
    println!("running the pipeline: source -> {chain} -> pose -> sink, one process each");
    let report = launch(&req)?;
    let text = std::fs::read_to_string(&report.results_path)?;
    let line: serde_json::Value =
        serde_json::from_str(text.lines().next().context("no result line")?)?;
    if let Some(err) = line.get("error") {
        anyhow::bail!("the pair failed: {err}");
    }
    let t = parse_transform(&line["T_target_source"]).context("result without T_target_source")?;
    println!("T_target_source:\n{t:.6}");
    println!(
        "pose error: RRE {:.3} deg, RTE {:.4} m ({} inliers)",
        rre_deg(&t, &pair.t_target_source),
        rte_m(&t, &pair.t_target_source),
        line["inliers"]
    );
    match temp {
        Some(temp) => {
            temp.close().context("remove the demo's temp folder")?;
            println!("(temp folder removed; pass --out DIR to keep the pair, results.jsonl and trace.json)");
        }
        None => println!(
            "results: {}\ntrace (Perfetto): {}",
            report.results_path.display(),
            out.join("trace.json").display()
        ),
    }
    Ok(())
}
