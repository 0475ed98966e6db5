//! `d3former synth`: synthetic datasets in the benchmark layouts.
//!
//! ```text
//! d3former synth indoor  --out DIR [--scenes 64] [--fragments-per-scene 16] [--frames-per-fragment 25] [--seed 0]
//! d3former synth outdoor --out DIR [--scenes 6]  [--fragments-per-scene 150] [--seed 0]
//! d3former synth indoor  --preview docs/synth-indoor-pair.png      (a picture of one quick pair)
//! ```
//!
//! Indoor writes the 3DMatch / 3DLoMatch layout (`fragments/`, `3dmatch/`,
//! `3dlomatch/`, `splits/`); outdoor the KITTI odometry layout (`sequences/`,
//! `poses/`, `pairs_{train,val,test}.txt`). For outdoor, `--scenes` counts
//! sequences and `--fragments-per-scene` sweeps per sequence. The output is
//! byte-identical for a seed on any `--threads`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use d3former_synth::top_view_png;
use d3former_synth::{generate_indoor, IndoorConfig};
use d3former_synth::{generate_outdoor, OutdoorConfig};
use d3former_synth::{generate_pair, generate_sweep_pair};

use super::output::progress_bar;

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum SynthKind {
    /// RGB-D fragments of procedural apartments (3DMatch-like).
    Indoor,
    /// 64-beam LiDAR sweeps of procedural streets (KITTI-like).
    Outdoor,
}

#[derive(clap::Args, Debug)]
pub struct SynthArgs {
    /// Which kind of dataset.
    #[arg(value_enum)]
    pub kind: SynthKind,
    /// Output folder (created). Optional with --preview.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Scenes (indoor, default 64) or sequences (outdoor, default 6).
    #[arg(long)]
    pub scenes: Option<usize>,
    /// Seed of everything generated (same seed, same bytes).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Fragments per scene (indoor, default 16) or sweeps per sequence (outdoor, default 150).
    #[arg(long)]
    pub fragments_per_scene: Option<usize>,
    /// Depth frames fused per fragment (indoor, default 25).
    #[arg(long)]
    pub frames_per_fragment: Option<u32>,
    /// Cast every n-th depth pixel in each direction (indoor, default 2).
    #[arg(long)]
    pub pixel_stride: Option<u32>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Full configuration as TOML, like every other config (see --print-config; a `.json`
    /// file is still read as JSON); the flags above override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print the effective configuration as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    /// Copy fragments into the benchmark folders instead of symlinking them (indoor).
    #[arg(long)]
    pub copy: bool,
    /// Write a top-view PNG (coloured by height) of one quick pair of this seed.
    #[arg(long)]
    pub preview: Option<PathBuf>,
}

fn load<T: serde::de::DeserializeOwned + Default>(path: &Option<PathBuf>) -> anyhow::Result<T> {
    let Some(p) = path else {
        return Ok(T::default());
    };
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    if p.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("json"))
    {
        return serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()));
    }
    toml::from_str(&text).with_context(|| format!("parsing {}", p.display()))
}

fn print_config<T: serde::Serialize>(cfg: &T) -> anyhow::Result<()> {
    print!(
        "{}",
        toml::to_string_pretty(cfg).context("writing the configuration as TOML")?
    );
    Ok(())
}

/// The progress callback the dataset generators report finished items to.
type Progress<'p> = &'p (dyn Fn(u64) + Sync);

/// The dataset part both kinds share: `generate` with `cfg` into `--out` under a progress
/// bar over `total` items named `what`; its summary and the seconds it took, or `None` when
/// only a preview was asked for (`--out` is required otherwise).
fn generate_out<'a, C, S, E>(
    args: &'a SynthArgs,
    generate: impl FnOnce(&Path, &C, Progress) -> Result<S, E>,
    cfg: &C,
    (total, what): (usize, &str),
) -> anyhow::Result<Option<(&'a Path, S, f64)>>
where
    E: std::error::Error + Send + Sync + 'static,
{
    let Some(out) = &args.out else {
        anyhow::ensure!(
            args.preview.is_some(),
            "--out DIR is required (or --preview FILE.png)"
        );
        return Ok(None);
    };
    let pb = progress_bar(total as u64, what);
    let t0 = Instant::now();
    let sum =
        generate(out, cfg, &|n| pb.inc(n)).with_context(|| format!("writing {}", out.display()))?;
    pb.finish_and_clear();
    Ok(Some((out, sum, t0.elapsed().as_secs_f64())))
}

fn stats(v: &mut [usize]) -> String {
    v.sort_unstable();
    if v.is_empty() {
        return "none".into();
    }
    format!(
        "min {} median {} max {}",
        v[0],
        v[v.len() / 2],
        v[v.len() - 1]
    )
}

pub fn run(args: SynthArgs) -> anyhow::Result<()> {
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(t) = args.threads {
        anyhow::ensure!(t > 0, "--threads must be at least 1");
        pool = pool.num_threads(t);
    }
    let pool = pool.build().context("starting the worker threads")?;
    pool.install(|| match args.kind {
        SynthKind::Indoor => indoor(&args),
        SynthKind::Outdoor => outdoor(&args),
    })
}

fn indoor(args: &SynthArgs) -> anyhow::Result<()> {
    let mut cfg: IndoorConfig = load(&args.config)?;
    cfg.seed = args.seed;
    cfg.scenes = args.scenes.unwrap_or(cfg.scenes);
    cfg.fragments_per_scene = args.fragments_per_scene.unwrap_or(cfg.fragments_per_scene);
    cfg.fragment.frames = args.frames_per_fragment.unwrap_or(cfg.fragment.frames);
    cfg.fragment.camera.pixel_stride = args
        .pixel_stride
        .unwrap_or(cfg.fragment.camera.pixel_stride);
    cfg.copy_fragments |= args.copy;
    if args.print_config {
        return print_config(&cfg);
    }
    if let Some(png) = &args.preview {
        let pair = generate_pair(args.seed)?;
        let world_src = pair.world_from_target * pair.t_target_source;
        top_view_png(
            png,
            &[
                (&pair.target, pair.world_from_target),
                (&pair.source, world_src),
            ],
        )?;
        println!(
            "wrote {} (target {} points, source {} points, overlap {:.3})",
            png.display(),
            pair.target.len(),
            pair.source.len(),
            pair.overlap
        );
    }
    let total = (cfg.scenes * cfg.fragments_per_scene, "fragments");
    let Some((out, sum, dt)) = generate_out(args, generate_indoor, &cfg, total)? else {
        return Ok(());
    };
    let pairs = sum.pairs_3dmatch + sum.pairs_3dlomatch;
    println!(
        "{}: {} scenes, {} fragments in {dt:.1} s ({:.2} fragments/s, {:.2} pairs/s)",
        out.display(),
        sum.scenes,
        sum.fragments,
        sum.fragments as f64 / dt,
        pairs as f64 / dt
    );
    println!(
        "pairs: 3dmatch (overlap > 0.3) {}, 3dlomatch (0.1-0.3) {}",
        sum.pairs_3dmatch, sum.pairs_3dlomatch
    );
    println!(
        "points per fragment: {}",
        stats(&mut sum.points_per_fragment.clone())
    );
    let mut hist = [0usize; 10];
    for o in &sum.overlaps {
        hist[((o * 10.0) as usize).min(9)] += 1;
    }
    println!("overlap of all pairs, 0.1 bins from 0: {hist:?}");
    Ok(())
}

fn outdoor(args: &SynthArgs) -> anyhow::Result<()> {
    let mut cfg: OutdoorConfig = load(&args.config)?;
    cfg.seed = args.seed;
    cfg.sequences = args.scenes.unwrap_or(cfg.sequences);
    cfg.frames_per_sequence = args.fragments_per_scene.unwrap_or(cfg.frames_per_sequence);
    if args.print_config {
        return print_config(&cfg);
    }
    if let Some(png) = &args.preview {
        let pair = generate_sweep_pair(args.seed, 8.0);
        let world_src = pair.world_from_target * pair.t_target_source;
        // Crop to 40 m around the target so the street stays readable.
        let crop = |c: &d3former_common::PointCloud| {
            d3former_common::PointCloud::new(
                c.points
                    .iter()
                    .copied()
                    .filter(|p| p[0].hypot(p[1]) < 40.0)
                    .collect(),
            )
        };
        let (t, s) = (crop(&pair.target), crop(&pair.source));
        top_view_png(png, &[(&t, pair.world_from_target), (&s, world_src)])?;
        println!(
            "wrote {} (target {} points, source {} points, 8 m apart)",
            png.display(),
            pair.target.len(),
            pair.source.len()
        );
    }
    let total = (cfg.sequences * cfg.frames_per_sequence, "sweeps");
    let Some((out, sum, dt)) = generate_out(args, generate_outdoor, &cfg, total)? else {
        return Ok(());
    };
    println!(
        "{}: {} sequences, {} sweeps in {dt:.1} s ({:.2} sweeps/s)",
        out.display(),
        sum.sequences,
        sum.sweeps,
        sum.sweeps as f64 / dt
    );
    println!(
        "points per sweep: {}",
        stats(&mut sum.points_per_sweep.clone())
    );
    let mean_d = sum.pairs.iter().map(|p| p.3).sum::<f64>() / sum.pairs.len().max(1) as f64;
    println!(
        "pairs: {} (mean distance {mean_d:.2} m, at most {} m)",
        sum.pairs.len(),
        cfg.max_pair_distance_m
    );
    Ok(())
}
