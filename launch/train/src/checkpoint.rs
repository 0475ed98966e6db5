//! Checkpoints: `RUN_DIR/checkpoint/{model,optimizer}.safetensors` + `state.json`,
//! written into `checkpoint.tmp/` and swapped in by renames, so a kill at any
//! moment leaves a complete checkpoint (`checkpoint/`, or `checkpoint.old/` during
//! the swap). `RUN_DIR/model.safetensors` is refreshed at every checkpoint; the models of
//! every `snapshot_every`-th step stay in `RUN_DIR/snapshots/`.

use std::collections::HashMap;
use std::path::Path;

use anyhow::{bail, Context, Result};
use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

/// What besides tensors a resumed run needs. Every random draw of the run is a
/// function of `(seed, epoch, index)`, so the step is the whole RNG state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// Steps done (the next step to run).
    pub step: u64,
    pub seed: u64,
    /// Training wall time so far, summed over runs.
    pub elapsed_s: f64,
}

fn write_dir(
    dir: &Path,
    model: &HashMap<String, Tensor>,
    optim: &HashMap<String, Tensor>,
    state: &TrainState,
) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    candle_core::safetensors::save(model, dir.join("model.safetensors"))?;
    candle_core::safetensors::save(optim, dir.join("optimizer.safetensors"))?;
    std::fs::write(dir.join("state.json"), serde_json::to_string_pretty(state)?)?;
    Ok(())
}

/// Writes a checkpoint of `model` tensors, optimiser state and `state`.
pub fn save_checkpoint(
    run_dir: &Path,
    model: &HashMap<String, Tensor>,
    optim: &HashMap<String, Tensor>,
    state: &TrainState,
) -> Result<()> {
    let (cur, tmp, old) = (
        run_dir.join("checkpoint"),
        run_dir.join("checkpoint.tmp"),
        run_dir.join("checkpoint.old"),
    );
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp)?;
    }
    write_dir(&tmp, model, optim, state)?;
    if old.exists() {
        std::fs::remove_dir_all(&old)?;
    }
    if cur.exists() {
        std::fs::rename(&cur, &old)?;
    }
    std::fs::rename(&tmp, &cur)?;
    if old.exists() {
        std::fs::remove_dir_all(&old)?;
    }
    write_model(&run_dir.join("model.safetensors"), model)
}

/// Keeps the model of step `step` as `RUN_DIR/snapshots/step-NNNNNN.safetensors` (with its
/// checksum), a candidate for a selection rule; a resumed run rewrites it identically.
pub fn save_snapshot(run_dir: &Path, model: &HashMap<String, Tensor>, step: u64) -> Result<()> {
    let dir = run_dir.join("snapshots");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    write_model(&dir.join(format!("step-{step:06}.safetensors")), model)
}

/// Writes `model` to `out` through `out.part` and a rename (a kill leaves the old file or
/// the new one, never half of one), then its `.sha256`.
fn write_model(out: &Path, model: &HashMap<String, Tensor>) -> Result<()> {
    let part = out.with_extension("safetensors.part");
    candle_core::safetensors::save(model, &part)?;
    std::fs::rename(&part, out)?;
    d3former_model::write_checksum(out)?;
    Ok(())
}

/// A loaded checkpoint.
pub struct Checkpoint {
    pub model: HashMap<String, Tensor>,
    pub optim: HashMap<String, Tensor>,
    pub state: TrainState,
}

/// Reads the newest complete checkpoint of `run_dir`.
pub fn load_checkpoint(run_dir: &Path) -> Result<Checkpoint> {
    for name in ["checkpoint", "checkpoint.old"] {
        let dir = run_dir.join(name);
        let state_path = dir.join("state.json");
        if !state_path.is_file() {
            continue;
        }
        let state: TrainState = serde_json::from_str(&std::fs::read_to_string(&state_path)?)
            .with_context(|| format!("parsing {}", state_path.display()))?;
        let load = |f: &str| {
            candle_core::safetensors::load(dir.join(f), &Device::Cpu)
                .with_context(|| format!("reading {}", dir.join(f).display()))
        };
        return Ok(Checkpoint {
            model: load("model.safetensors")?,
            optim: load("optimizer.safetensors")?,
            state,
        });
    }
    bail!("no checkpoint in {} (nothing to resume)", run_dir.display())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn save_then_load_round_trips_and_replaces() {
        let dir = tempfile::tempdir().unwrap();
        let t = |v: f32| {
            HashMap::from([(
                "w".to_string(),
                Tensor::new(&[v, 2.0], &Device::Cpu).unwrap(),
            )])
        };
        assert!(load_checkpoint(dir.path()).is_err());
        save_checkpoint(
            dir.path(),
            &t(1.0),
            &t(3.0),
            &TrainState {
                step: 5,
                seed: 1,
                elapsed_s: 2.0,
            },
        )
        .unwrap();
        save_checkpoint(
            dir.path(),
            &t(7.0),
            &t(8.0),
            &TrainState {
                step: 9,
                seed: 1,
                elapsed_s: 4.0,
            },
        )
        .unwrap();
        let c = load_checkpoint(dir.path()).unwrap();
        assert_eq!(c.state.step, 9);
        assert_eq!(c.model["w"].to_vec1::<f32>().unwrap(), vec![7.0, 2.0]);
        assert_eq!(c.optim["w"].to_vec1::<f32>().unwrap(), vec![8.0, 2.0]);
        assert!(dir.path().join("model.safetensors").is_file());
        assert!(
            !dir.path().join("checkpoint.tmp").exists()
                && !dir.path().join("checkpoint.old").exists()
        );
    }
}
