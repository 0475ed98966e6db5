//! `d3former weights`: inspect safetensors weight files and import GeoTransformer
//! checkpoints.
//!
//! - `d3former weights info FILE.safetensors`: every tensor (name, dtype, shape) and the
//!   parameter count (buffers such as `*.kernel_points` counted apart).
//! - `d3former weights import CKPT.pth.tar --preset 3dmatch|kitti --out FILE.safetensors`:
//!   maps a GeoTransformer checkpoint (PyTorch zip format, state dict under `model`)
//!   onto the preset's key paths, checks every shape, reports missing keys (initialised
//!   with the model's seeded init) and unexpected keys (dropped), writes safetensors.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use d3former_backbone::checkpoint::{map_state_dict, read_torch_checkpoint, to_f32, ImportReport};
use d3former_backbone::weights_io::{model_tensors, save_safetensors};
use d3former_backbone::{is_buffer, seeded_var_builder, BackboneConfig, KpConvFpn};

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
            let cfg = crate::model::ModelConfig::load(&preset)?;
            let model = crate::model::Model::random(&cfg, seed)?;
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

/// The key paths and initial values of the preset's model.
///
/// Currently the backbone (`backbone.*`); keys of the transformer and matching heads
/// (`transformer.*`, `optimal_transport.*`) are carried over from the checkpoint
/// unchecked until the full model's var names are wired in here.
pub fn preset_tensors(preset: &str, seed: u64) -> anyhow::Result<HashMap<String, Tensor>> {
    let cfg = BackboneConfig::preset(preset).with_context(|| format!("unknown preset {preset}"))?;
    let map = VarMap::new();
    let vb = seeded_var_builder(&map, seed, HashMap::new(), DType::F32, &Device::Cpu);
    let backbone = KpConvFpn::new(vb.pp("backbone"), &cfg)?;
    Ok(model_tensors(&map, &backbone.named_buffers()))
}

/// Import summary: the mapping report plus keys carried over unchecked.
#[derive(Debug)]
pub struct Imported {
    pub report: ImportReport,
    pub unchecked: Vec<String>,
}

fn carried_unchecked(key: &str) -> bool {
    key.starts_with("transformer.") || key.starts_with("optimal_transport.")
}

pub fn import(a: &ImportArgs) -> anyhow::Result<Imported> {
    let model = preset_tensors(&a.preset, a.seed)?;
    let ckpt = read_torch_checkpoint(&a.checkpoint)?;
    let (unchecked, ckpt): (Vec<_>, Vec<_>) = ckpt
        .into_iter()
        .partition(|(k, _)| carried_unchecked(k.strip_prefix("module.").unwrap_or(k)));
    let (mut merged, mut report) = map_state_dict(ckpt, &model)?;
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
    let mut names = Vec::new();
    for (k, t) in unchecked {
        let k = k.strip_prefix("module.").map(str::to_string).unwrap_or(k);
        names.push(k.clone());
        merged.insert(k, t);
    }
    names.sort();
    report.unexpected.sort();
    let merged = to_f32(merged)?;
    save_safetensors(&a.out, &merged)?;
    Ok(Imported {
        report,
        unchecked: names,
    })
}

fn print_report(imp: &Imported, out: &Path) {
    let r = &imp.report;
    println!("mapped {} tensors onto the preset", r.mapped.len());
    let mut groups: BTreeMap<&str, &Vec<String>> = BTreeMap::new();
    groups.insert("missing (initialised)", &r.missing);
    groups.insert("unexpected (dropped)", &r.unexpected);
    groups.insert("carried over unchecked", &imp.unchecked);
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
    use d3former_backbone::torch_zip::write_torch_zip;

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
        // A "trained" checkpoint: the 3dmatch backbone with other values (seed 99), one
        // key left out, a transformer key and a stray key added.
        let trained = preset_tensors("3dmatch", 99).unwrap();
        let mut entries: Vec<(String, Tensor)> = trained.clone().into_iter().collect();
        entries.sort_by(|a, b| a.0.cmp(&b.0));
        entries.retain(|(k, _)| k != "backbone.decoder2.mlp.bias");
        let proj = Tensor::arange(0f32, 8.0, &Device::Cpu)
            .unwrap()
            .reshape((2, 4))
            .unwrap();
        entries.push(("transformer.in_proj.weight".into(), proj));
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
        let imp = import(&args).unwrap();
        assert_eq!(imp.report.missing, vec!["backbone.decoder2.mlp.bias"]);
        assert_eq!(imp.report.unexpected, vec!["stray.counter"]);
        assert_eq!(imp.unchecked, vec!["transformer.in_proj.weight"]);
        assert_eq!(imp.report.mapped.len(), trained.len() - 1);

        let written = candle_core::safetensors::load(&out, &Device::Cpu).unwrap();
        let init = preset_tensors("3dmatch", 0).unwrap();
        for (k, t) in &written {
            let want = if k == "backbone.decoder2.mlp.bias" {
                &init[k]
            } else if k.starts_with("transformer.") {
                continue;
            } else {
                &trained[k]
            };
            let a = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let b = want.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            assert_eq!(a, b, "{k}");
        }
        assert_eq!(written.len(), trained.len() + 1);
        let text = info(&out).unwrap();
        assert!(text.contains("backbone.encoder1_1.KPConv.weights\tF32\t[15, 1, 64]"));
        // 6,009,600 backbone parameters + the 8 of the carried transformer tensor.
        assert!(
            text.contains("6009608 parameters"),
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
