//! `d3former train`: trains a preset on a dataset folder (docs/method.md §11).
//!
//! ```text
//! d3former train --preset indoor-small --data DIR --out RUN_DIR [--phase baseline|full]
//!                [--init FILE] [--steps N] [--seed S] [--resume]
//! ```
//!
//! Ctrl-C (SIGINT) or SIGTERM finishes the current step, writes a checkpoint and
//! exits; `--resume` continues from it bit for bit.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{bail, Result};
use indicatif::{ProgressBar, ProgressStyle};

use d3former_model::ModelConfig;
use d3former_train::{Layout, Phase, TrainConfig, Trainer};

#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// Model preset (`indoor-small`, `outdoor-small`, `3dmatch`, `kitti`) or a config TOML.
    #[arg(long, default_value = "indoor-small")]
    pub preset: String,
    /// Dataset root (3DMatch-like layout with splits/, or KITTI-like with pairs_<split>.txt).
    #[arg(long)]
    pub data: PathBuf,
    /// Run folder: config.toml, model.safetensors, train_log.jsonl, checkpoint/.
    #[arg(long)]
    pub out: PathBuf,
    /// `baseline` = model [A] (phase 1); `full` = model [D] from the baseline (phase 2).
    /// Default: the training config's `phase` (`baseline` in the family defaults).
    #[arg(long, value_enum)]
    pub phase: Option<Phase>,
    /// Initial weights (phase full: the baseline's model.safetensors).
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Total steps of the run (one pair each). Default: the training config's.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Seed of the initialisation, the pair order and the augmentations. Default: the
    /// training config's `seed` (7351 in the shipped configs).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Continue the run in --out from its last checkpoint (other flags but --steps ignored).
    #[arg(long)]
    pub resume: bool,
    /// A TOML with training-config overrides (optimiser, loss, data, intervals), read over
    /// `configs/train/threedmatch.toml` or `kitti.toml` (the data folder's family).
    #[arg(long)]
    pub train_config: Option<PathBuf>,
    /// Checkpoint interval in seconds.
    #[arg(long)]
    pub checkpoint_every_s: Option<f64>,
    /// Validate every N steps (0 = only at the end).
    #[arg(long)]
    pub val_every: Option<u64>,
}

/// A flag that SIGINT and SIGTERM set (signal-hook's handler only stores to the atomic).
fn stop_flag() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))?;
    }
    Ok(stop)
}

/// The training config: `--train-config` read over the defaults of the dataset's family
/// (`configs/train/threedmatch.toml` or `kitti.toml`, by the `--data` folder's layout), then
/// the flags.
fn train_config(args: &TrainArgs) -> Result<TrainConfig> {
    let layout = Layout::detect(&args.data)?;
    let mut cfg = match &args.train_config {
        Some(p) => TrainConfig::load(p, layout)?,
        None => TrainConfig::defaults(layout)?,
    };
    // The flags override the file only when given: a config that says `phase = "full"`
    // trained phase baseline while `--phase` had a default.
    if let Some(p) = args.phase {
        cfg.phase = p;
    }
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    if let Some(s) = args.steps {
        cfg.steps = s;
    }
    if let Some(s) = args.checkpoint_every_s {
        cfg.checkpoint_every_s = s;
    }
    if let Some(v) = args.val_every {
        cfg.val_every = v;
    }
    Ok(cfg)
}

pub fn run(args: TrainArgs) -> Result<()> {
    let mut trainer = if args.resume {
        let mut t = Trainer::resume(&args.out, &args.data)?;
        if let Some(s) = args.steps {
            t.cfg.steps = s;
        }
        t
    } else {
        let preset = ModelConfig::load(&args.preset)?;
        let cfg = train_config(&args)?;
        if cfg.phase == Phase::Full && args.init.is_none() {
            bail!("--phase full needs --init BASELINE_RUN/model.safetensors (the phase-1 result)");
        }
        Trainer::create(&args.out, &args.data, cfg, &preset, args.init.as_deref())?
    };
    let stop = stop_flag()?;
    let bar = ProgressBar::new(trainer.cfg.steps);
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} steps (eta {eta}) {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    tracing::info!(
        "training {} phase {:?} from step {} to {} ({} parameters) -> {}",
        trainer.model.cfg.name,
        trainer.cfg.phase,
        trainer.state.step,
        trainer.cfg.steps,
        trainer.model.parameter_count(),
        args.out.display()
    );
    trainer.run(&stop, &bar)?;
    bar.finish();
    let how = if stop.load(Ordering::SeqCst) {
        "stopped (checkpoint written; continue with --resume)"
    } else {
        "done"
    };
    tracing::info!(
        "{how} at step {} after {:.0} s of training",
        trainer.state.step,
        trainer.state.elapsed_s
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The file's phase and seed hold unless the flags are given.
    #[test]
    fn the_flags_override_the_training_config_only_when_given() {
        use clap::Parser;
        #[derive(Parser)]
        struct Cli {
            #[command(flatten)]
            train: TrainArgs,
        }
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("splits")).unwrap(); // a 3DMatch-like folder
        let file = dir.path().join("t.toml");
        std::fs::write(&file, "phase = \"full\"\nseed = 11\n").unwrap();
        let cfg = |flags: &[&str]| {
            let mut argv = vec!["t", "--data", dir.path().to_str().unwrap(), "--out", "o"];
            argv.extend(["--train-config", file.to_str().unwrap()]);
            argv.extend(flags);
            train_config(&Cli::parse_from(argv).train).unwrap()
        };
        let c = cfg(&[]);
        assert_eq!((c.phase, c.seed), (Phase::Full, 11));
        let c = cfg(&["--phase", "baseline", "--seed", "5"]);
        assert_eq!((c.phase, c.seed), (Phase::Baseline, 5));
    }

    /// A real SIGTERM to this process sets the flag (and, through signal-hook, does not kill it).
    #[test]
    fn sigterm_sets_the_stop_flag() {
        let stop = stop_flag().unwrap();
        assert!(!stop.load(Ordering::SeqCst));
        signal_hook::low_level::raise(signal_hook::consts::SIGTERM).unwrap();
        assert!(stop.load(Ordering::SeqCst));
    }
}
