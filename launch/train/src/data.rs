//! The training set: pairs of a synthetic (or real) benchmark folder, a seeded
//! pair order per epoch and the augmentations, all a function of
//! `(seed, epoch, index)` so that a resumed run sees exactly the same samples.
//!
//! Layouts:
//! - indoor (3DMatch-like): `DIR/splits/<split>.txt` names the scenes; the pairs are
//!   those of `DIR/3dmatch/<scene>/gt.log` and `DIR/3dlomatch/<scene>/gt.log`
//!   (overlap >= 0.1, as GeoTransformer's training metadata);
//! - outdoor (KITTI-like): `DIR/pairs_<split>.txt` with poses (`KittiBenchmark`).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use d3former_common::io::{read_cloud, read_name_list, KittiBenchmark, ThreeDMatchBenchmark};
use d3former_common::Transform;
use nalgebra::{Matrix4, Vector3, Vector4};
use rand::seq::index::sample;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Folder layout of a dataset.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Layout {
    ThreeDMatch,
    Kitti,
}

/// Augmentation and loading numbers (defaults: `configs/train/<family>.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    pub layout: Layout,
    /// Random subset of at most this many points per cloud (0 = all).
    pub point_limit: usize,
    /// Per-coordinate noise: U(-noise/2, noise/2) as GeoTransformer's code does (its
    /// comment says "gaussian"), or N(0, noise^2) with `gaussian_noise`.
    pub noise_m: f64,
    pub gaussian_noise: bool,
    /// A uniform random rotation of one cloud (chosen by a coin).
    pub rotate: bool,
    /// Rotation curriculum: the random rotation's angle is scaled by `cap / 180` (same
    /// axis), where the cap grows linearly from `rotation_start_deg` to 180 over the first
    /// `rotation_ramp_steps` steps of the run (0: full SO(3) from the first step). At the
    /// end of the ramp the rotations are exactly uniform over SO(3) (Haar).
    pub rotation_start_deg: f64,
    pub rotation_ramp_steps: u64,
    /// LiDAR-like turns instead of SO(3): with `Some(t)`, `rotate` turns the cloud about
    /// its sensor's vertical (z, through the origin, where a sweep's sensor sits) by a
    /// uniform angle, then tilts it by at most `t` degrees (uniform angle, axis uniform in
    /// the horizontal plane): full yaw and a few degrees of pitch / roll. The curriculum's
    /// cap scales the yaw. `None` (the default): uniform over SO(3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tilt_max_deg: Option<f64>,
    /// Both clouds scaled by U(min, max) .
    pub scale_min: f64,
    pub scale_max: f64,
    /// Each cloud shifted by U(-shift, shift)^3 .
    pub shift_m: f64,
}

impl Layout {
    /// The layout of a dataset folder: `splits/` (3DMatch-like) or `pairs_train.txt`
    /// (KITTI-like).
    pub fn detect(root: &Path) -> Result<Self> {
        if root.join("splits").is_dir() {
            Ok(Self::ThreeDMatch)
        } else if root.join("pairs_train.txt").is_file() {
            Ok(Self::Kitti)
        } else {
            bail!(
                "{} is no dataset: neither splits/ (3DMatch-like) nor pairs_train.txt (KITTI-like)",
                root.display()
            )
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct PairRef {
    /// `scene/target-source` (or `seq/target-source`).
    pub name: String,
    pub target_path: PathBuf,
    pub source_path: PathBuf,
    pub t_target_source: Transform,
}

/// A loaded (and possibly augmented) pair.
#[derive(Clone, Debug)]
pub struct Sample {
    pub name: String,
    pub target: Vec<[f32; 3]>,
    pub source: Vec<[f32; 3]>,
    pub t_target_source: Transform,
}

/// The pairs of one split.
#[derive(Clone, Debug)]
pub struct PairSet {
    pub pairs: Vec<PairRef>,
}

fn read_split(root: &Path, split: &str) -> Result<Vec<String>> {
    let path = root.join("splits").join(format!("{split}.txt"));
    read_name_list(&path).with_context(|| format!("reading the split list {}", path.display()))
}

impl PairSet {
    /// The pairs of `split` (`train`, `val`, `test`) under `root`.
    pub fn open(root: &Path, layout: Layout, split: &str) -> Result<Self> {
        let pairs = match layout {
            Layout::ThreeDMatch => {
                let scenes = read_split(root, split)?;
                let mut pairs = Vec::new();
                for bench in ["3dmatch", "3dlomatch"] {
                    let dir = root.join(bench);
                    if !dir.is_dir() {
                        continue;
                    }
                    let b = ThreeDMatchBenchmark::open(&dir)
                        .with_context(|| format!("opening {}", dir.display()))?;
                    for s in b.scenes.iter().filter(|s| scenes.contains(&s.name)) {
                        for p in &s.pairs {
                            pairs.push(PairRef {
                                name: format!("{}/{}-{}", s.name, p.target, p.source),
                                target_path: s.fragment_path(p.target)?,
                                source_path: s.fragment_path(p.source)?,
                                t_target_source: p.t_target_source,
                            });
                        }
                    }
                }
                // One order whatever the folder listing: by name.
                pairs.sort_by(|a, b| a.name.cmp(&b.name));
                pairs.dedup_by(|a, b| a.name == b.name);
                pairs
            }
            Layout::Kitti => {
                let b = KittiBenchmark::open(root, split)
                    .with_context(|| format!("opening the KITTI layout {}", root.display()))?;
                b.pairs
                    .iter()
                    .map(|p| PairRef {
                        name: format!("{:02}/{}-{}", p.seq, p.target, p.source),
                        target_path: b.velodyne_path(p.seq, p.target),
                        source_path: b.velodyne_path(p.seq, p.source),
                        t_target_source: p.t_target_source,
                    })
                    .collect()
            }
        };
        if pairs.is_empty() {
            bail!("no {split} pairs under {}", root.display());
        }
        Ok(Self { pairs })
    }

    pub fn len(&self) -> usize {
        self.pairs.len()
    }
}

/// SplitMix64 of a word sequence: the seed of one RNG stream.
pub fn mix_seed(words: &[u64]) -> u64 {
    let mut z = 0x9E37_79B9_7F4A_7C15u64;
    for &w in words {
        z = z.wrapping_add(w).wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
    }
    z
}

const STREAM_ORDER: u64 = 1;
const STREAM_AUGMENT: u64 = 2;

/// The pair order of `epoch`: a seeded permutation of `0..n`.
pub fn epoch_order(seed: u64, epoch: u64, n: usize) -> Vec<usize> {
    let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(&[seed, STREAM_ORDER, epoch]));
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        order.swap(i, rng.random_range(0..=i));
    }
    order
}

/// Box-Muller standard normal.
fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

fn apply(t: &Matrix4<f64>, pts: &mut [[f32; 3]]) {
    for p in pts.iter_mut() {
        let v = t * Vector4::new(p[0] as f64, p[1] as f64, p[2] as f64, 1.0);
        *p = [v[0] as f32, v[1] as f32, v[2] as f32];
    }
}

fn subsample(pts: Vec<[f32; 3]>, limit: usize, rng: &mut ChaCha8Rng) -> Vec<[f32; 3]> {
    if limit == 0 || pts.len() <= limit {
        return pts;
    }
    let mut idx = sample(rng, pts.len(), limit).into_vec();
    idx.sort_unstable();
    idx.into_iter().map(|i| pts[i]).collect()
}

impl DataConfig {
    /// The curriculum's angle cap (degrees) at training step `step`.
    pub fn rotation_cap_deg(&self, step: u64) -> f64 {
        let start = self.rotation_start_deg.clamp(0.0, 180.0);
        if self.rotation_ramp_steps == 0 || step >= self.rotation_ramp_steps {
            return 180.0;
        }
        start + (180.0 - start) * step as f64 / self.rotation_ramp_steps as f64
    }
}

/// A Haar-uniform rotation with its angle scaled by `cap_deg / 180` (axis kept).
fn capped_rotation(rng: &mut ChaCha8Rng, cap_deg: f64) -> Matrix4<f64> {
    let q = d3former_common::geometry::uniform_rotation(rng);
    if cap_deg >= 180.0 {
        return q.to_homogeneous();
    }
    match q.axis_angle() {
        Some((axis, angle)) => {
            nalgebra::UnitQuaternion::from_axis_angle(&axis, angle * cap_deg / 180.0)
                .to_homogeneous()
        }
        None => Matrix4::identity(),
    }
}

/// Applies `A_t` to the target and `A_s` to the source (similarities), keeping the
/// GT consistent: `T' = A_t T A_s^-1`; then adds the noise. `rotation_cap_deg`: see
/// [`DataConfig::rotation_cap_deg`].
pub fn augment(
    sample_in: Sample,
    cfg: &DataConfig,
    rng: &mut ChaCha8Rng,
    rotation_cap_deg: f64,
) -> Sample {
    let Sample {
        name,
        mut target,
        mut source,
        t_target_source,
    } = sample_in;
    let mut a_t = Matrix4::<f64>::identity();
    let mut a_s = Matrix4::<f64>::identity();
    if cfg.rotate {
        let r = match cfg.tilt_max_deg {
            None => capped_rotation(rng, rotation_cap_deg),
            Some(t) => d3former_common::geometry::yaw_tilt_rotation(rng, rotation_cap_deg, t)
                .to_homogeneous(),
        };
        if rng.random::<f64>() > 0.5 {
            a_t = r;
        } else {
            a_s = r;
        }
    }
    if cfg.scale_max > cfg.scale_min || cfg.scale_min != 1.0 {
        let s = cfg.scale_min + (cfg.scale_max - cfg.scale_min) * rng.random::<f64>();
        let sc = Matrix4::new_scaling(s);
        a_t = sc * a_t;
        a_s = sc * a_s;
    }
    if cfg.shift_m > 0.0 {
        let mut shift = || Vector3::from_fn(|_, _| rng.random_range(-cfg.shift_m..=cfg.shift_m));
        a_t = Matrix4::new_translation(&shift()) * a_t;
        a_s = Matrix4::new_translation(&shift()) * a_s;
    }
    apply(&a_t, &mut target);
    apply(&a_s, &mut source);
    // A_s is a similarity: invert it in general form.
    let a_s_inv = a_s.try_inverse().unwrap_or_else(Matrix4::identity);
    let t = a_t * t_target_source * a_s_inv;
    if cfg.noise_m > 0.0 {
        for p in target.iter_mut().chain(source.iter_mut()) {
            for c in p.iter_mut() {
                let n = if cfg.gaussian_noise {
                    gauss(rng) * cfg.noise_m
                } else {
                    (rng.random::<f64>() - 0.5) * cfg.noise_m
                };
                *c += n as f32;
            }
        }
    }
    Sample {
        name,
        target,
        source,
        t_target_source: t,
    }
}

/// Loads pair `pair` as sample `index` of `epoch`: subsampled, and augmented when
/// `train` is set (with the rotation curriculum at `step`); every random draw comes from
/// `(seed, epoch, index)`.
pub fn load_sample(
    pair: &PairRef,
    cfg: &DataConfig,
    seed: u64,
    (epoch, index, step): (u64, u64, u64),
    train: bool,
) -> Result<Sample> {
    let read = |p: &Path| {
        read_cloud(p)
            .with_context(|| format!("reading {}", p.display()))
            .map(|c| c.points)
    };
    let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(&[seed, STREAM_AUGMENT, epoch, index]));
    let target = subsample(read(&pair.target_path)?, cfg.point_limit, &mut rng);
    let source = subsample(read(&pair.source_path)?, cfg.point_limit, &mut rng);
    let s = Sample {
        name: pair.name.clone(),
        target,
        source,
        t_target_source: pair.t_target_source,
    };
    Ok(if train {
        augment(s, cfg, &mut rng, cfg.rotation_cap_deg(step))
    } else {
        s
    })
}

#[cfg(test)]
mod tests;
