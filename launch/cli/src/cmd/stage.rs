//! `d3former stage <name>`: one pipeline stage as a process (started by `launch`).

use std::path::PathBuf;

use anyhow::Context;
use d3former_msg::StageId;

use d3former_pipeline::{fatal_path, Fatal, StageCtx, FATAL_EXIT};

#[derive(clap::Args, Debug)]
pub struct StageArgs {
    /// source | describe | match | pose | sink (learned path: backbone | fedl | rkdl).
    pub name: String,
    /// Pipeline id (must match the run spec's).
    #[arg(long)]
    pub pipeline: String,
    /// The run spec the launcher wrote.
    #[arg(long)]
    pub run: PathBuf,
    /// Which replica of the stage this process is (0-based).
    #[arg(long, default_value_t = 0)]
    pub replica: usize,
    /// How many replicas of the stage run (they split the clouds or pairs by id).
    #[arg(long, default_value_t = 1)]
    pub replicas: usize,
    /// Model preset (model stages).
    #[arg(long)]
    pub preset: Option<String>,
    /// Model weights (model stages).
    #[arg(long)]
    pub model: Option<PathBuf>,
}

pub fn run(args: StageArgs) -> anyhow::Result<()> {
    let stage =
        StageId::from_name(&args.name).with_context(|| format!("unknown stage {:?}", args.name))?;
    // Every log line of this process carries the stage and replica (the span's fields).
    let span = tracing::info_span!("stage", stage = stage.name(), replica = args.replica);
    let _entered = span.enter();
    let started = std::time::Instant::now();
    let run_dir = args.run.parent().map(PathBuf::from).unwrap_or_default();
    let fatal_file = fatal_path(&run_dir, stage.name(), args.replica);
    let result = run_stage(args, stage);
    match &result {
        Ok(()) => tracing::debug!(
            elapsed_ms = started.elapsed().as_millis() as u64,
            "finished"
        ),
        Err(e) => tracing::error!("{}", d3former_model::one_line(e)),
    }
    // The node is gone by now (run_stage dropped it), so exiting here leaves nothing behind.
    if let Err(e) = &result {
        if e.chain().any(|c| c.is::<Fatal>()) {
            let _ = std::fs::write(&fatal_file, d3former_model::one_line(e));
            std::process::exit(FATAL_EXIT);
        }
    }
    result
}

fn run_stage(args: StageArgs, stage: StageId) -> anyhow::Result<()> {
    let mut ctx = StageCtx::new(&args.run, stage, args.replica, args.replicas)?;
    if ctx.spec.pipeline_id != args.pipeline {
        anyhow::bail!(
            "--pipeline {} but the run spec is for {}",
            args.pipeline,
            ctx.spec.pipeline_id
        );
    }
    // A stage's own model / preset (TOML `[stages.<name>]`) overrides the run's.
    if let Some(model) = args.model {
        ctx.spec.options.model = Some(
            std::path::absolute(&model).with_context(|| format!("resolve {}", model.display()))?,
        );
    }
    if let Some(preset) = args.preset {
        ctx.spec.options.preset = Some(preset);
    }
    d3former_pipeline::run_stage(stage, ctx)
}
