//! `d3former weights`: inspect safetensors weight files and import GeoTransformer
//! checkpoints.
//!
//! - `d3former weights info FILE.safetensors`: every tensor (name, dtype, shape) and the
//!   parameter count (buffers such as `*.kernel_points` counted apart).
//! - `d3former weights import CKPT.pth.tar --preset 3dmatch|kitti --out FILE.safetensors`:
//!   maps a GeoTransformer checkpoint (PyTorch zip format, state dict under `model`)
//!   onto the key paths of the preset's whole model (the one `weights init` writes), checks every shape, reports missing keys (initialised
//!   with the model's seeded init) and unexpected keys (dropped), writes safetensors.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use candle_core::Tensor;
use d3former_backbone::{
    is_buffer, map_state_dict, read_torch_checkpoint, save_safetensors, to_f32, ImportReport,
};
use d3former_model::{Model, ModelConfig};

#[derive(clap::Args, Debug)]
pub struct WeightsArgs {
    #[command(subcommand)]
    pub command: WeightsCommand,
}

#[derive(clap::Subcommand, Debug)]
pub enum WeightsCommand {
    /// List the tensors of a safetensors file and count its parameters.
    Info {
        /// A `.safetensors` weight file.
        file: PathBuf,
    },
    /// Map a GeoTransformer checkpoint onto a preset and write safetensors.
    Import(ImportArgs),
    /// Write seeded random weights of a preset (for smoke tests and timing).
    Init {
        /// Preset name (indoor-small, outdoor-small, 3dmatch, kitti) or config TOML.
        #[arg(long)]
        preset: String,
        /// Seed of the random initialisation.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output `.safetensors` file.
        #[arg(long)]
        out: PathBuf,
    },
}

#[derive(clap::Args, Debug)]
pub struct ImportArgs {
    /// GeoTransformer checkpoint (`.pth.tar`, PyTorch zip format).
    pub checkpoint: PathBuf,
    /// The preset whose key paths the checkpoint is mapped onto.
    #[arg(long, value_parser = ["3dmatch", "kitti"])]
    pub preset: String,
    /// Output `.safetensors` file.
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the initialisation of keys the checkpoint lacks.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn run(args: WeightsArgs) -> anyhow::Result<()> {
    match args.command {
        WeightsCommand::Info { file } => {
            print!("{}", info(&file)?);
            Ok(())
        }
        WeightsCommand::Init { preset, seed, out } => {
            let cfg = d3former_model::ModelConfig::load(&preset)?;
            let model = d3former_model::Model::random(&cfg, seed)?;
            model.save(&out)?;
            println!(
                "{}: {} parameters ({} in FEDL's saliency layers), seed {seed} -> {}",
                cfg.name,
                model.parameter_count(),
                model.fedl_extra_parameter_count(),
                out.display()
            );
            Ok(())
        }
        WeightsCommand::Import(a) => {
            let report = import(&a)?;
            print_report(&report, &a.out);
            Ok(())
        }
    }
}

/// The text `weights info` prints.
pub fn info(file: &Path) -> anyhow::Result<String> {
    let bytes = std::fs::read(file).with_context(|| format!("reading {}", file.display()))?;
    let st = safetensors::SafeTensors::deserialize(&bytes)
        .with_context(|| format!("{}: not a safetensors file", file.display()))?;
    let mut rows: Vec<(String, String, Vec<usize>)> = st
        .tensors()
        .into_iter()
        .map(|(name, view)| (name, format!("{:?}", view.dtype()), view.shape().to_vec()))
        .collect();
    rows.sort();
    let (mut params, mut buffers) = (0usize, 0usize);
    let mut out = String::new();
    for (name, dtype, shape) in &rows {
        let n: usize = shape.iter().product();
        if is_buffer(name) {
            buffers += n;
        } else {
            params += n;
        }
        out.push_str(&format!("{name}\t{dtype}\t{shape:?}\n"));
    }
    out.push_str(&format!(
        "{} tensors, {params} parameters ({:.2} M), {buffers} buffer values\n",
        rows.len(),
        params as f64 / 1e6
    ));
    Ok(out)
}

/// The key paths and initial values of the preset's whole model (backbone, transformer,
/// optimal transport), seeded: the same model `weights init` writes.
pub fn preset_tensors(preset: &str, seed: u64) -> anyhow::Result<HashMap<String, Tensor>> {
    let cfg = ModelConfig::load(preset)?;
    Ok(Model::random(&cfg, seed)?.tensors())
}

pub fn import(a: &ImportArgs) -> anyhow::Result<ImportReport> {
    let model = preset_tensors(&a.preset, a.seed)?;
    let ckpt = read_torch_checkpoint(&a.checkpoint)?;
    let (merged, mut report) = map_state_dict(ckpt, &model)?;
    if !report.mismatched.is_empty() {
        let lines: Vec<String> = report
            .mismatched
            .iter()
            .map(|(k, c, m)| format!("  {k}: checkpoint {c:?}, model {m:?}"))
            .collect();
        bail!(
            "{}: {} shape mismatches against preset {}:\n{}",
            a.checkpoint.display(),
            lines.len(),
            a.preset,
            lines.join("\n")
        );
    }
    report.unexpected.sort();
    let merged = to_f32(merged)?;
    save_safetensors(&a.out, &merged)?;
    Ok(report)
}

fn print_report(r: &ImportReport, out: &Path) {
    println!("mapped {} tensors onto the preset", r.mapped.len());
    let mut groups: BTreeMap<&str, &Vec<String>> = BTreeMap::new();
    groups.insert("missing (initialised)", &r.missing);
    groups.insert("unexpected (dropped)", &r.unexpected);
    for (what, keys) in groups {
        println!("{} {what}", keys.len());
        for k in keys {
            println!("  {k}");
        }
    }
    println!("wrote {}", out.display());
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use d3former_backbone::write_torch_zip;

    /// A fresh scratch directory (no tempfile dependency in this crate).
    fn scratch(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("d3former-weights-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn import_maps_a_geotransformer_checkpoint_exactly() {
        let dir = scratch("import");
        let ckpt_path = dir.join("geotransformer-3dmatch.pth.tar");
        let out = dir.join("model.safetensors");
        // A "trained" checkpoint: the whole 3dmatch model (backbone, transformer, optimal
        // transport) with other values (seed 99), one key of each part left out, a stray key
        // added.
        let trained = preset_tensors("3dmatch", 99).unwrap();
        let mut entries: Vec<(String, Tensor)> = trained.clone().into_iter().collect();
        entries.sort_by(|a, b| a.0.cmp(&b.0));
        let transformer_key = entries
            .iter()
            .map(|(k, _)| k.clone())
            .find(|k| k.starts_with("transformer."))
            .unwrap();
        let mut missing = vec![
            "backbone.decoder2.mlp.bias".to_string(),
            "optimal_transport.alpha".to_string(),
            transformer_key,
        ];
        missing.sort();
        entries.retain(|(k, _)| !missing.contains(k));
        entries.push((
            "stray.counter".into(),
            Tensor::new(&[3i64], &Device::Cpu).unwrap(),
        ));
        write_torch_zip(&ckpt_path, &entries, Some("model")).unwrap();

        let args = ImportArgs {
            checkpoint: ckpt_path,
            preset: "3dmatch".into(),
            out: out.clone(),
            seed: 0,
        };
        let report = import(&args).unwrap();
        let mut got = report.missing.clone();
        got.sort();
        assert_eq!(got, missing);
        assert_eq!(report.unexpected, vec!["stray.counter"]);
        assert_eq!(report.mapped.len(), trained.len() - 3);

        let written = candle_core::safetensors::load(&out, &Device::Cpu).unwrap();
        assert_eq!(written.len(), trained.len());
        let init = preset_tensors("3dmatch", 0).unwrap();
        for (k, t) in &written {
            let want = if missing.contains(k) {
                &init[k]
            } else {
                &trained[k]
            };
            let a = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let b = want.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            assert_eq!(a, b, "{k}");
        }
        // The written file loads as the preset's model, every shape checked.
        let cfg = ModelConfig::load("3dmatch").unwrap();
        let model = Model::load(&cfg, &out).unwrap();
        let text = info(&out).unwrap();
        assert!(text.contains("backbone.encoder1_1.KPConv.weights\tF32\t[15, 1, 64]"));
        assert!(
            text.contains(&format!(" {} parameters", model.parameter_count())),
            "{}",
            text.lines().last().unwrap()
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn mismatched_shapes_are_an_error() {
        let dir = scratch("mismatch");
        let ckpt_path = dir.join("bad.pth.tar");
        let w = Tensor::zeros((15, 1, 32), DType::F32, &Device::Cpu).unwrap();
        write_torch_zip(
            &ckpt_path,
            &[("backbone.encoder1_1.KPConv.weights".into(), w)],
            Some("model"),
        )
        .unwrap();
        let args = ImportArgs {
            checkpoint: ckpt_path,
            preset: "3dmatch".into(),
            out: dir.join("o.safetensors"),
            seed: 0,
        };
        let err = import(&args).unwrap_err().to_string();
        assert!(err.contains("encoder1_1.KPConv.weights"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
