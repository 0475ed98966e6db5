//! The training loop: one pair per step, Adam with the per-epoch schedule,
//! clipping, JSONL log, periodic validation, checkpoints every few minutes and on
//! a stop request (Ctrl-C), and a bit-for-bit `--resume`.
//!
//! `RUN_DIR/`: `config.toml` (the model config of this phase, loadable by
//! `register --model`), `model.safetensors`, `train_config.toml`, `train_log.jsonl`,
//! `checkpoint/`, and for phase `full` `init.safetensors` (the baseline whose
//! frozen backbone drives the saliency segmentation).

use std::collections::HashMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::VarMap;
use d3former_backbone::{frozen_var_builder, is_buffer, seeded_var_builder, KpConvFpn};
use serde_json::json;

use super::checkpoint::{load_checkpoint, save_checkpoint, save_snapshot, TrainState};
use super::config::{Phase, SegmentWith, TrainConfig};
use super::data::{epoch_order, load_sample, mix_seed, Layout, PairSet};
use super::forward::{train_losses, Segmenter};
use super::optim::{clip_grad_norm, Adam};
use super::validate::validate;
use d3former_model::{Model, ModelConfig};

/// The model config of a phase: baseline turns FEDL attention and saliency filtering off.
pub fn phase_model_config(base: &ModelConfig, phase: Phase) -> ModelConfig {
    let mut c = base.clone();
    let on = phase == Phase::Full;
    c.fedl.fedl_attention = on;
    c.rkdl.saliency_filter = on;
    c
}

/// A model whose variables come from `tensors` where present, seeded otherwise.
pub fn build_model(
    cfg: &ModelConfig,
    tensors: HashMap<String, Tensor>,
    seed: u64,
) -> Result<Model> {
    let varmap = VarMap::new();
    let vb = seeded_var_builder(&varmap, seed, tensors, DType::F32, &Device::Cpu);
    let m = Model::new(vb, cfg)?;
    Ok(Model { varmap, ..m })
}

fn frozen_backbone(cfg: &ModelConfig, tensors: HashMap<String, Tensor>) -> Result<KpConvFpn> {
    let vb = frozen_var_builder(&VarMap::new(), 0, tensors, DType::F32, &Device::Cpu);
    Ok(KpConvFpn::new(vb.pp("backbone"), &cfg.backbone)?)
}

/// The model's trainable variables by name, sorted: the varmap is a `HashMap`, whose order
/// changes from process to process, and every sum over variables (the per-module gradient
/// norms of the log) must add in one order to give the same bits in every run.
fn named_vars(model: &Model) -> Vec<(String, Var)> {
    let data = model
        .varmap
        .data()
        .lock()
        .map(|d| d.clone())
        .unwrap_or_default();
    let mut vars: Vec<(String, Var)> = data.into_iter().filter(|(n, _)| !is_buffer(n)).collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    vars
}

/// A training run in `run_dir`.
pub struct Trainer {
    pub run_dir: PathBuf,
    pub cfg: TrainConfig,
    pub model: Model,
    seg: Option<KpConvFpn>,
    adam: Adam,
    train: PairSet,
    val: Option<PairSet>,
    pub state: TrainState,
    /// The trained variables grouped by their top-level module (`backbone`, `fedl`, `rkdl`).
    module_vars: Vec<(String, Vec<Var>)>,
}

/// Gradient norm of each module's variables (before clipping).
fn module_grad_norms(
    grads: &candle_core::backprop::GradStore,
    modules: &[(String, Vec<Var>)],
) -> Result<serde_json::Map<String, serde_json::Value>> {
    let mut out = serde_json::Map::new();
    for (name, vars) in modules {
        let refs: Vec<&Var> = vars.iter().collect();
        out.insert(name.clone(), json!(super::optim::grad_norm(grads, &refs)?));
    }
    Ok(out)
}

fn group_by_module(vars: &[(String, Var)]) -> Vec<(String, Vec<Var>)> {
    let mut out: Vec<(String, Vec<Var>)> = Vec::new();
    for (name, v) in vars {
        let module = name.split('.').next().unwrap_or(name).to_string();
        match out.iter_mut().find(|(m, _)| *m == module) {
            Some((_, list)) => list.push(v.clone()),
            None => out.push((module, vec![v.clone()])),
        }
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

impl Trainer {
    /// Starts a fresh run: writes the configs, builds the model (from `init` where
    /// given; phase `full` needs it: the baseline weights).
    pub fn create(
        run_dir: &Path,
        data_dir: &Path,
        cfg: TrainConfig,
        preset: &ModelConfig,
        init: Option<&Path>,
    ) -> Result<Self> {
        if run_dir.join("checkpoint").exists() {
            bail!(
                "{} already holds a run: use --resume, or another --out",
                run_dir.display()
            );
        }
        std::fs::create_dir_all(run_dir)
            .with_context(|| format!("creating {}", run_dir.display()))?;
        let mcfg = phase_model_config(preset, cfg.phase);
        if cfg.phase == Phase::Full {
            let Some(init) = init else {
                bail!("phase full starts from the baseline: pass --init BASELINE/model.safetensors")
            };
            std::fs::copy(init, run_dir.join("init.safetensors"))
                .with_context(|| format!("copying {}", init.display()))?;
        }
        std::fs::write(run_dir.join("config.toml"), mcfg.to_toml())?;
        std::fs::write(run_dir.join("train_config.toml"), toml::to_string(&cfg)?)?;
        let _ = std::fs::remove_file(run_dir.join("train_log.jsonl"));
        let tensors = match init {
            Some(p) => candle_core::safetensors::load(p, &Device::Cpu)
                .with_context(|| format!("reading --init {}", p.display()))?,
            None => HashMap::new(),
        };
        let model = build_model(&mcfg, tensors, cfg.seed)?;
        let state = TrainState {
            step: 0,
            seed: cfg.seed,
            elapsed_s: 0.0,
        };
        Self::assemble(run_dir, data_dir, cfg, model, None, state)
    }

    /// Continues the run in `run_dir` from its newest checkpoint.
    pub fn resume(run_dir: &Path, data_dir: &Path) -> Result<Self> {
        // Read over the defaults: a run saved before a key existed resumes with the key's
        // default. The saved `data.layout` names the family; the data folder's layout is
        // only asked for where it does not, so an undetectable folder fails where its pairs
        // are opened, naming what is missing there.
        let cfg = TrainConfig::load(
            &run_dir.join("train_config.toml"),
            Layout::detect(data_dir).ok(),
        )?;
        let mcfg = ModelConfig::from_toml(
            &std::fs::read_to_string(run_dir.join("config.toml"))?,
            "config.toml",
        )?;
        let ck = load_checkpoint(run_dir)?;
        let model = build_model(&mcfg, ck.model, cfg.seed)?;
        Self::assemble(run_dir, data_dir, cfg, model, Some(ck.optim), ck.state)
    }

    fn assemble(
        run_dir: &Path,
        data_dir: &Path,
        cfg: TrainConfig,
        model: Model,
        optim: Option<HashMap<String, Tensor>>,
        state: TrainState,
    ) -> Result<Self> {
        let seg = match (cfg.phase, cfg.segment_with) {
            (Phase::Full, SegmentWith::Frozen) => Some(frozen_backbone(
                &model.cfg,
                candle_core::safetensors::load(run_dir.join("init.safetensors"), &Device::Cpu)?,
            )?),
            _ => None,
        };
        let named = named_vars(&model);
        let module_vars = group_by_module(&named);
        let mut adam = Adam::new(named, &cfg.optim)?;
        if let Some(o) = optim {
            adam.load_state(&o)?;
        }
        let train = PairSet::open(data_dir, cfg.data.layout, "train")?;
        let val = PairSet::open(data_dir, cfg.data.layout, "val").ok();
        let t = Self {
            run_dir: run_dir.to_path_buf(),
            cfg,
            model,
            seg,
            adam,
            train,
            val,
            state,
            module_vars,
        };
        t.trim_log()?;
        Ok(t)
    }

    /// Drops log lines of steps after the checkpoint (they will be redone).
    fn trim_log(&self) -> Result<()> {
        let path = self.run_dir.join("train_log.jsonl");
        let Ok(text) = std::fs::read_to_string(&path) else {
            return Ok(());
        };
        let keep: String = text
            .lines()
            .filter(|l| {
                serde_json::from_str::<serde_json::Value>(l)
                    .ok()
                    .and_then(|v| v["step"].as_u64())
                    .is_some_and(|s| s <= self.state.step)
            })
            .map(|l| format!("{l}\n"))
            .collect();
        std::fs::write(&path, keep)?;
        Ok(())
    }

    fn segmenter(&self) -> Segmenter<'_> {
        match (self.cfg.phase, self.cfg.segment_with, &self.seg) {
            (Phase::Full, SegmentWith::Own, _) => Segmenter::Own,
            (_, _, Some(bb)) => Segmenter::Frozen(bb),
            _ => Segmenter::Off,
        }
    }

    fn log(&self, line: serde_json::Value) -> Result<()> {
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(self.run_dir.join("train_log.jsonl"))?;
        writeln!(f, "{line}")?;
        Ok(())
    }

    /// Writes a checkpoint of the current state.
    pub fn checkpoint(&self) -> Result<()> {
        save_checkpoint(
            &self.run_dir,
            &self.model.tensors(),
            &self.adam.state_tensors()?,
            &self.state,
        )
    }

    /// One step; returns `(loss, coarse, fine, grad_norm, skipped)`.
    fn step(&mut self) -> Result<serde_json::Value> {
        let n = self.train.len() as u64;
        let (step, seed) = (self.state.step, self.cfg.seed);
        let (epoch, index) = (step / n, step % n);
        let pair = &self.train.pairs[epoch_order(seed, epoch, n as usize)[index as usize]];
        let t_sample = Instant::now();
        let s = load_sample(pair, &self.cfg.data, seed, (epoch, index, step), true)?;
        let sub = mix_seed(&[seed, 3, step]);
        let pt = self.model.prepare_training(&s.target, sub)?;
        let ps = self.model.prepare_training(&s.source, sub ^ 1)?;
        let sample_ms = t_sample.elapsed().as_secs_f64() * 1e3;
        let lr = self.cfg.optim.lr_at(step, epoch);
        let out = train_losses(
            &self.model,
            self.segmenter(),
            &pt,
            &ps,
            &s.t_target_source,
            &self.cfg.loss,
            sub,
        )?;
        let mut rec = json!({ "step": step + 1, "epoch": epoch, "lr": lr, "pair": s.name });
        match out {
            None => rec["skipped"] = json!("no GT superpoint overlap"),
            Some(l) => {
                let loss = l.total.to_dtype(DType::F64)?.to_scalar::<f64>()?;
                let t_bwd = std::time::Instant::now();
                // The custom ops' backward spans (`backward.kpconv`, `.geo_scores`, ...)
                // are logged beside the total: the rest is candle's generic backward.
                let (grads, spans) = d3former_common::profile::record(|| l.total.backward());
                let mut grads = grads?;
                let backward_ms = t_bwd.elapsed().as_secs_f64() * 1e3;
                let vars = self.adam.vars().into_iter().cloned().collect::<Vec<_>>();
                let refs: Vec<&Var> = vars.iter().collect();
                let by_module = module_grad_norms(&grads, &self.module_vars)?;
                let norm = clip_grad_norm(&mut grads, &refs, self.cfg.optim.grad_clip_norm)?;
                rec["grad_norm_by_module"] = json!(by_module);
                rec["feat_spread"] = json!(l.spread);
                rec["rotation_cap_deg"] = json!(if self.cfg.data.rotate {
                    self.cfg.data.rotation_cap_deg(step)
                } else {
                    0.0
                });
                rec["loss"] = json!(loss);
                rec["coarse"] = json!(l.coarse);
                rec["fine"] = json!(l.fine);
                rec["grad_norm"] = json!(norm);
                rec["gt_pairs"] = json!(l.gt_pairs);
                rec["fine_pairs"] = json!(l.fine_pairs);
                rec["superpoints"] = json!(l.superpoints);
                let mut ms: serde_json::Map<String, serde_json::Value> = l
                    .forward_ms
                    .iter()
                    .map(|(k, v)| (k.to_string(), json!(v.round())))
                    .collect();
                ms.insert("backward".into(), json!(backward_ms.round()));
                // Loading, augmenting and preparing the pair (voxel grid, pyramid).
                ms.insert("sample".into(), json!(sample_ms.round()));
                for t in d3former_common::profile::totals(&spans) {
                    ms.insert(t.name, json!((t.seconds * 1e4).round() / 10.0));
                }
                rec["ms"] = serde_json::Value::Object(ms);
                if loss.is_finite() && norm.is_finite() {
                    self.adam.step(&grads, lr)?;
                } else {
                    rec["skipped"] = json!("non-finite loss or gradient");
                }
            }
        }
        self.state.step += 1;
        Ok(rec)
    }

    /// Validation on the val split (if there is one), logged.
    pub fn validate(&self) -> Result<()> {
        let Some(val) = &self.val else { return Ok(()) };
        let m = validate(
            &self.model,
            val,
            &self.cfg.data,
            self.cfg.val_pairs,
            self.cfg.seed,
            false,
        )?;
        let mut line = json!({ "step": self.state.step, "val": m });
        if self.cfg.val_rotated {
            line["val_rotated"] = json!(validate(
                &self.model,
                val,
                &self.cfg.data,
                self.cfg.val_pairs,
                self.cfg.seed,
                true
            )?);
        }
        self.log(line)
    }

    /// Runs until `cfg.steps` or a stop request; checkpoints on the way and at the end.
    pub fn run(&mut self, stop: &AtomicBool, bar: &indicatif::ProgressBar) -> Result<()> {
        let total = self.cfg.steps;
        bar.set_length(total);
        bar.set_position(self.state.step);
        let mut last_ck = Instant::now();
        let mut window = (Instant::now(), self.state.step);
        while self.state.step < total && !stop.load(Ordering::SeqCst) {
            let t0 = Instant::now();
            let mut rec = self.step()?;
            let step_s = t0.elapsed().as_secs_f64();
            self.state.elapsed_s += step_s;
            // The whole step's wall time (sample, forward, backward, clipping, update): the
            // number the training-speed goal is about (`log_every = 1` logs every step).
            rec["step_ms"] = json!((step_s * 1e3).round());
            let done = self.state.step;
            if done.is_multiple_of(self.cfg.log_every.max(1)) || done == 1 || done == total {
                let rate = (done - window.1) as f64 / window.0.elapsed().as_secs_f64().max(1e-9);
                window = (Instant::now(), done);
                rec["steps_per_s"] = json!(rate);
                self.log(rec.clone())?;
                bar.set_message(format!(
                    "loss {:.4} | {rate:.2} steps/s",
                    rec["loss"].as_f64().unwrap_or(f64::NAN)
                ));
            }
            bar.set_position(done);
            if self.cfg.val_every > 0 && done.is_multiple_of(self.cfg.val_every) && done < total {
                self.validate()?;
            }
            if self.cfg.snapshot_every > 0 && done.is_multiple_of(self.cfg.snapshot_every) {
                save_snapshot(&self.run_dir, &self.model.tensors(), done)?;
            }
            if last_ck.elapsed().as_secs_f64() >= self.cfg.checkpoint_every_s {
                self.checkpoint()?;
                last_ck = Instant::now();
            }
        }
        if self.state.step >= total {
            self.validate()?;
        }
        self.checkpoint()
    }
}

#[cfg(test)]
mod tests;
