//! `d3former eval`: registration benchmarks on 3DMatch / 3DLoMatch / KITTI layout folders.
//!
//! Every cloud's per-cloud stage (descriptors / backbone) runs once and is reused for all
//! the pairs it is part of. Metrics follow docs/method.md §12.

use std::collections::HashMap;
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use d3former_common::geometry::{
    centroid, transform_points, turn_about, uniform_rotation, yaw_tilt_rotation,
};
use d3former_common::io::read_cloud;
use d3former_common::metrics::{
    feature_match_recall, inlier_ratio, kitti_registered, registration_recall, rmse2, rre_deg,
    rte_m, transform_information, PairOutcome, RMSE2_THRESHOLD,
};
use d3former_common::Transform;
use d3former_pose::Estimator;
use nalgebra::Matrix6;
use serde::Serialize;
use serde_json::json;

use d3former_common::Correspondences;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::eval_pairs::{EvalPair, PairSelection};
use super::output::{progress_bar, write_json};
use crate::choices::{Benchmark, EstimatorArg, FrontEndArgs};
use d3former_model::{
    mean_curve, repeatability_curves, superpoint_pir, KeypointRadii, KeypointRecord, KR_COUNTS,
};
use d3former_model::{CloudFeatures, LearnedCloud, Method, RegisterOptions, Registrar, Scene};

#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// Which benchmark the folder holds.
    #[arg(long, value_enum)]
    pub benchmark: Benchmark,
    #[command(flatten)]
    pub pairs: PairSelection,
    /// Correspondence front end.
    #[arg(long, value_enum, default_value_t = Method::Fpfh)]
    pub method: Method,
    /// Pose estimator.
    #[arg(long, value_enum, default_value_t = EstimatorArg::Ransac)]
    pub estimator: EstimatorArg,
    /// Comma-separated sample counts, one run each. Learned: Table 1's sampling plan
    /// (default 5000). FPFH: a seeded random subset of this many of its correspondences
    /// (default: all of them).
    #[arg(long, value_delimiter = ',')]
    pub samples: Option<Vec<usize>>,
    /// Voxel size in metres (FPFH path); default: 0.05 indoors, 0.3 on KITTI.
    #[arg(long)]
    pub voxel_size: Option<f32>,
    /// RANSAC iterations per pair.
    #[arg(long, default_value_t = 50_000)]
    pub ransac_iters: usize,
    /// Seed of every random choice (RANSAC, FPFH's --samples subset, random keypoints).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[command(flatten)]
    pub front_end: FrontEndArgs,
    /// Write the JSON summary to this file, or `-` for stdout.
    #[arg(long)]
    pub json: Option<String>,
    /// RotatedMatch protocol: turn each pair's source about its centroid by a uniform
    /// random rotation seeded by this number and the pair's names (the ground truth and
    /// the information matrix of the RMSE follow the turned frame).
    #[arg(long, value_name = "SEED")]
    pub rotate_source: Option<u64>,
    /// With --rotate-source: LiDAR-like turns instead of SO(3), a uniform yaw about the
    /// vertical (z) through the source's centroid, then a tilt of at most DEG degrees about
    /// a uniform horizontal axis.
    #[arg(long, value_name = "DEG", requires = "rotate_source", value_parser = tilt_degrees)]
    pub rotate_tilt_max: Option<f64>,
    /// Print the relative-rotation statistics of the pairs' ground truth (angle median /
    /// 90th percentile, rotation axis against the camera's vertical image axis) and stop:
    /// nothing is registered.
    #[arg(long)]
    pub rotation_stats: bool,
    /// Learned method: plot the keypoint repeatability curve (dense saliency vs random
    /// keypoints, mean over the pairs of the first sample count) to this PNG.
    #[arg(long)]
    pub kr_plot: Option<PathBuf>,
}

/// One evaluated pair of the `per_pair` list.
#[derive(Clone, Debug, Serialize)]
pub struct PairRecord {
    pub scene: String,
    pub target: String,
    pub source: String,
    /// Flattened: the pair's JSON keeps `registered`, `rmse2`, ... as its own keys.
    #[serde(flatten)]
    pub score: PoseScore,
    pub ir: f64,
    /// Correspondences handed to the estimator.
    pub correspondences: usize,
    pub time_ms: f64,
    /// Per cloud (source, target): the superpoints FEDL saw (learned, after the superpoint
    /// budget) or the described points (FPFH).
    pub work_size: (usize, usize),
    /// Learned method: PIR and keypoint repeatability of the pair.
    #[serde(skip_serializing_if = "Option::is_none", flatten)]
    pub keypoints: Option<KeypointRecord>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// A pose estimate scored by its benchmark's own rule (`eval`'s pairs, `bench rotation`'s
/// rows): the default is a pair without a pose.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PoseScore {
    pub registered: bool,
    /// 3DMatch error `e^T Sigma e / Sigma[0,0]` (null on KITTI or when no pose was found).
    pub rmse2: Option<f64>,
    pub rre_deg: Option<f64>,
    pub rte_m: Option<f64>,
}

impl PoseScore {
    /// `t` against `gt`: RRE and RTE, and registered by the KITTI rule (`kitti`) or else
    /// by the 3DMatch RMSE with the information matrix `info`.
    pub fn of(t: &Transform, gt: &Transform, info: &Matrix6<f64>, kitti: bool) -> Self {
        let rmse2 = (!kitti).then(|| rmse2(t, gt, info));
        PoseScore {
            registered: match rmse2 {
                Some(e2) => e2 < RMSE2_THRESHOLD,
                None => kitti_registered(t, gt),
            },
            rmse2,
            rre_deg: Some(rre_deg(t, gt)),
            rte_m: Some(rte_m(t, gt)),
        }
    }
}

/// One run's summary (one run per `--samples` count): what `eval --json` prints.
#[derive(Clone, Debug, Serialize)]
pub struct EvalSummary {
    pub benchmark: Benchmark,
    pub method: Method,
    pub estimator: Estimator,
    pub samples: Option<usize>,
    pub rotate_source: Option<u64>,
    /// The LiDAR-like turns' largest tilt (`--rotate-tilt-max`); absent: SO(3) turns.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rotate_tilt_max_deg: Option<f64>,
    /// Flattened, as `score` in [`PairRecord`]: `pairs`, `registered`, `rr`, `rr_pairs`.
    #[serde(flatten)]
    pub recall: Recall,
    pub fmr: f64,
    /// Learned method: patch inlier ratio of the superpoint matches.
    pub pir: Option<f64>,
    /// Learned method: keypoint repeatability curves.
    pub kr: Option<KrCurves>,
    pub ir: f64,
    /// Means over the registered pairs.
    pub rre_deg: Option<f64>,
    pub rte_m: Option<f64>,
    pub median_time_ms: f64,
    pub per_pair: Vec<PairRecord>,
}

/// A run's registration recall, by the benchmark's rule for which pairs count.
#[derive(Clone, Debug, Serialize)]
pub struct Recall {
    /// Pairs that count for RR (3DMatch: `j > i + 1`; KITTI: all).
    pub pairs: usize,
    pub registered: usize,
    /// The benchmark's RR (3DMatch: mean over scenes).
    pub rr: f64,
    /// RR pooled over the counting pairs.
    pub rr_pairs: f64,
}

impl Recall {
    /// KITTI: every pair counts and RR is pooled; 3DMatch: [`registration_recall`].
    fn of(records: &[PairRecord], kitti: bool) -> Self {
        if kitti {
            let registered = records.iter().filter(|r| r.score.registered).count();
            let rr = registered as f64 / records.len() as f64;
            return Recall {
                pairs: records.len(),
                registered,
                rr,
                rr_pairs: rr,
            };
        }
        let outcomes: Vec<PairOutcome> = records
            .iter()
            .filter_map(|r| {
                Some(PairOutcome {
                    scene: r.scene.clone(),
                    target: r.target.parse().ok()?,
                    source: r.source.parse().ok()?,
                    registered: r.score.registered,
                })
            })
            .collect();
        let s = registration_recall(&outcomes);
        Recall {
            pairs: s.pairs,
            registered: s.registered,
            rr: s.rr,
            rr_pairs: s.rr_pairs,
        }
    }
}

/// Keypoint repeatability at `counts` keypoints: dense saliency against random keypoints.
#[derive(Clone, Debug, Serialize)]
pub struct KrCurves {
    pub counts: [usize; 8],
    pub saliency: Vec<f64>,
    pub random: Vec<f64>,
}

pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    let kitti = args.benchmark == Benchmark::Kitti;
    let scene_kind = if kitti { Scene::Outdoor } else { Scene::Indoor };
    let root = &args.pairs.root;
    if args.rotation_stats {
        let gts = super::rotation_stats::ground_truth_under(root, args.pairs.scenes.as_deref())?;
        let stats = super::rotation_stats::RotationStats::of(&gts);
        eprintln!("{}", stats.table_row(&root.display().to_string()));
        if let Some(dest) = &args.json {
            write_json(dest, &stats)?;
        }
        return Ok(());
    }
    let pairs = args.pairs.load(args.benchmark.name())?;

    let method = args.method;
    let samples_list: Vec<Option<usize>> = match (&args.samples, method) {
        (Some(list), _) => list.iter().copied().map(Some).collect(),
        (None, Method::Learned) => vec![Some(5000)],
        (None, Method::Fpfh) => vec![None],
    };
    anyhow::ensure!(
        args.kr_plot.is_none() || method == Method::Learned,
        "--kr-plot needs --method learned"
    );

    let mut reports = Vec::new();
    for &samples in &samples_list {
        let opts = RegisterOptions {
            method,
            estimator: args.estimator.into(),
            scene: Some(scene_kind),
            voxel_size_m: args.voxel_size,
            ransac_iters: args.ransac_iters,
            seed: args.seed,
            samples: samples.unwrap_or(5000),
            // eval describes each cloud once for all its pairs: no rotation search here.
            rotations: 1,
            ..args.front_end.options()
        };
        let registrar = Registrar::new(&opts, scene_kind)?;
        let fpfh_samples = if method == Method::Fpfh {
            samples
        } else {
            None
        };
        let records = evaluate(
            &registrar,
            &pairs,
            kitti,
            fpfh_samples,
            args.rotate_source.map(|seed| SourceTurns {
                seed,
                tilt_max_deg: args.rotate_tilt_max,
            }),
        )?;
        let summary = summarize(&args, samples, records, kitti);
        print_table(&summary, kitti);
        reports.push(summary);
    }
    if let Some(png) = &args.kr_plot {
        let kr = reports[0]
            .kr
            .clone()
            .context("--kr-plot needs --method learned")?;
        let title = format!("{} ({} pairs)", args.benchmark, pairs.len());
        super::plot::repeatability_png(
            png,
            &title,
            &KR_COUNTS,
            &[("dense saliency", kr.saliency), ("random", kr.random)],
        )?;
        tracing::info!("wrote {}", png.display());
    }
    if let Some(dest) = &args.json {
        let value = if reports.len() == 1 {
            serde_json::to_value(reports.remove(0))?
        } else {
            json!({ "runs": reports })
        };
        write_json(dest, &value)?;
    }
    Ok(())
}

/// The learned path of one pair: correspondences plus PIR and keypoint repeatability.
fn learned_pair(
    registrar: &Registrar,
    s: &LearnedCloud,
    t: &LearnedCloud,
    pair: &EvalPair,
    kitti: bool,
    seed: u64,
) -> anyhow::Result<(Correspondences, KeypointRecord)> {
    let out = registrar.match_learned(s, t)?;
    let radii = KeypointRadii::for_kitti(kitti);
    let (src_dense, tgt_dense) = (&s.backbone.dense_points, &t.backbone.dense_points);
    let pir = superpoint_pir(
        &out,
        src_dense,
        tgt_dense,
        &pair.t_target_source,
        radii.patch_overlap_m,
    );
    let (kr_saliency, kr_random) = repeatability_curves(
        &out,
        src_dense,
        tgt_dense,
        &pair.t_target_source,
        radii.repeatability_m,
        seed,
    );
    let rec = KeypointRecord {
        pir,
        superpoint_matches: out.superpoint_matches.len(),
        kr_saliency,
        kr_random,
    };
    Ok((out.correspondences, rec))
}

/// How `--rotate-source` turns each pair's source.
#[derive(Clone, Copy, Debug, PartialEq)]
struct SourceTurns {
    seed: u64,
    /// `None`: uniform over SO(3) (RotatedMatch); `Some(t)`: uniform yaw, tilt <= t degrees.
    tilt_max_deg: Option<f64>,
}

/// `--rotate-tilt-max`: degrees in `[0, 180]`.
fn tilt_degrees(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(t) if (0.0..=180.0).contains(&t) => Ok(t),
        Ok(t) => Err(format!("{t} is outside [0, 180] degrees")),
        Err(e) => Err(format!("{s:?} is no number of degrees: {e}")),
    }
}

/// The turn of `pair`'s source about the source's centroid, drawn from the seed and the
/// pair's names (so a subset of the pairs, or another order, gives every pair the same
/// turn): uniform over SO(3) (the RotatedMatch protocol) or LiDAR-like.
fn source_turn(pair: &EvalPair, source: &[[f32; 3]], turns: SourceTurns) -> Transform {
    // FNV-1a: a hash that stays the same across Rust versions and platforms.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in format!("{}/{}/{}", pair.scene, pair.target_id, pair.source_id).bytes() {
        h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(turns.seed ^ h);
    let rotation = match turns.tilt_max_deg {
        None => uniform_rotation(&mut rng),
        Some(t) => yaw_tilt_rotation(&mut rng, 180.0, t),
    };
    turn_about(&rotation, &centroid(source))
}

/// `pair` with its source turned by `m`: `T' = T M^-1`, `gt.info` moved with the frame
/// (the points it sums over are the turned ones).
fn turned_pair(pair: &EvalPair, m: &Transform) -> anyhow::Result<EvalPair> {
    let m_inv = m
        .try_inverse()
        .context("the source turn is not invertible")?;
    Ok(EvalPair {
        t_target_source: pair.t_target_source * m_inv,
        info: transform_information(&pair.info, m),
        ..pair.clone()
    })
}

fn evaluate(
    registrar: &Registrar,
    pairs: &[EvalPair],
    kitti: bool,
    fpfh_samples: Option<usize>,
    rotate_source: Option<SourceTurns>,
) -> anyhow::Result<Vec<PairRecord>> {
    let bar = progress_bar(pairs.len() as u64, "pairs");
    // Per-cloud features, computed once per fragment and reused (the time is charged to
    // the first pair that needs the cloud).
    // Entries are dropped after their last pair, so memory stays bounded by the clouds
    // still to be used (KITTI: each sweep is in at most a few pairs).
    let mut uses: HashMap<&PathBuf, usize> = HashMap::new();
    for pair in pairs {
        *uses.entry(&pair.source_path).or_default() += 1;
        *uses.entry(&pair.target_path).or_default() += 1;
    }
    let mut cache: HashMap<PathBuf, CloudFeatures> = HashMap::new();
    let mut records = Vec::with_capacity(pairs.len());
    let ir_threshold_m = if kitti { 1.0 } else { 0.1 };
    for pair in pairs {
        let start = Instant::now();
        for path in [&pair.source_path, &pair.target_path] {
            let turned = rotate_source.is_some() && path == &pair.source_path;
            if !cache.contains_key(path) && !turned {
                let cloud = read_cloud(path)?;
                cache.insert(
                    path.clone(),
                    registrar
                        .describe(&cloud)
                        .with_context(|| path.display().to_string())?,
                );
            }
        }
        // RotatedMatch: the turned source is described for this pair alone; `pair` below is
        // the turned pair (its GT maps the turned source), `unturned` the original.
        let unturned = pair;
        let (turned, turn, pair) = match rotate_source {
            Some(rs) => {
                let mut cloud = read_cloud(&pair.source_path)?;
                let m = source_turn(pair, &cloud.points, rs);
                transform_points(&m, &mut cloud.points);
                let f = registrar
                    .describe(&cloud)
                    .with_context(|| pair.source_path.display().to_string())?;
                (Some(f), Some(m), turned_pair(pair, &m)?)
            }
            None => (None, None, pair.clone()),
        };
        let pair = &pair;
        let seed = registrar.opts.seed ^ (records.len() as u64);
        let source_features = turned.as_ref().unwrap_or_else(|| &cache[&pair.source_path]);
        let size = |f: &CloudFeatures| match f {
            CloudFeatures::Fpfh(d) => d.points.len(),
            CloudFeatures::Learned(l) => l.backbone.superpoints.len(),
        };
        // The turned source's own features when the source was turned.
        let work_size = (size(source_features), size(&cache[&pair.target_path]));
        let (corr, keypoints) = match (source_features, &cache[&pair.target_path]) {
            (CloudFeatures::Learned(s), CloudFeatures::Learned(t)) => {
                let (c, k) = learned_pair(registrar, s, t, pair, kitti, seed)?;
                (c, Some(k))
            }
            (s, t) => {
                let c = registrar.correspond(s, t)?;
                let c = match fpfh_samples {
                    Some(n) => d3former_model::subsample(c, n, seed),
                    None => c,
                };
                (c, None)
            }
        };
        let estimate = registrar.estimate(&corr);
        let time_ms = start.elapsed().as_secs_f64() * 1e3;
        let ir = if corr.is_empty() {
            0.0
        } else {
            inlier_ratio(&corr, &pair.t_target_source, ir_threshold_m)
        };
        // The pose is scored in the unturned source frame (`T_est M`), by the benchmark's own
        // formula and gt.info: the 3DMatch error depends on the frame's origin for rotation
        // errors (see `d3former_common::metrics::rmse`), so this keeps RotatedMatch numbers
        // comparable with the plain ones.
        let estimate = estimate.map(|r| match &turn {
            Some(m) => r.t_target_source * m,
            None => r.t_target_source,
        });
        let mut rec = record(unturned, estimate, ir, time_ms, kitti);
        rec.keypoints = keypoints;
        rec.correspondences = corr.len();
        rec.work_size = work_size;
        records.push(rec);
        for path in [&pair.source_path, &pair.target_path] {
            if let Some(n) = uses.get_mut(path) {
                *n -= 1;
                if *n == 0 {
                    cache.remove(path);
                }
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(records)
}

fn record(
    pair: &EvalPair,
    est: anyhow::Result<Transform>,
    ir: f64,
    time_ms: f64,
    kitti: bool,
) -> PairRecord {
    let (score, error) = match est {
        Ok(t) => (
            PoseScore::of(&t, &pair.t_target_source, &pair.info, kitti),
            None,
        ),
        Err(e) => (PoseScore::default(), Some(format!("{e:#}"))),
    };
    PairRecord {
        scene: pair.scene.clone(),
        target: pair.target_id.clone(),
        source: pair.source_id.clone(),
        score,
        ir,
        correspondences: 0,
        time_ms,
        work_size: (0, 0),
        keypoints: None,
        error,
    }
}

fn summarize(
    args: &EvalArgs,
    samples: Option<usize>,
    records: Vec<PairRecord>,
    kitti: bool,
) -> EvalSummary {
    let irs: Vec<f64> = records.iter().map(|r| r.ir).collect();
    let mut times: Vec<f64> = records.iter().map(|r| r.time_ms).collect();
    times.sort_by(f64::total_cmp);
    let median_time_ms = times.get(times.len() / 2).copied().unwrap_or(0.0);
    let mean = |f: &dyn Fn(&PairRecord) -> Option<f64>| {
        let v: Vec<f64> = records
            .iter()
            .filter(|r| r.score.registered)
            .filter_map(f)
            .collect();
        if v.is_empty() {
            None
        } else {
            Some(v.iter().sum::<f64>() / v.len() as f64)
        }
    };
    let kp: Vec<&KeypointRecord> = records
        .iter()
        .filter_map(|r| r.keypoints.as_ref())
        .collect();
    let (pir, kr) = if kp.is_empty() {
        (None, None)
    } else {
        (
            Some(kp.iter().map(|k| k.pir).sum::<f64>() / kp.len() as f64),
            Some(KrCurves {
                counts: KR_COUNTS,
                saliency: mean_curve(&kp.iter().map(|k| &k.kr_saliency).collect::<Vec<_>>()),
                random: mean_curve(&kp.iter().map(|k| &k.kr_random).collect::<Vec<_>>()),
            }),
        )
    };
    EvalSummary {
        benchmark: args.benchmark,
        method: args.method,
        estimator: Estimator::from(args.estimator),
        samples,
        rotate_source: args.rotate_source,
        rotate_tilt_max_deg: args.rotate_tilt_max,
        recall: Recall::of(&records, kitti),
        fmr: feature_match_recall(&irs, 0.05),
        pir,
        kr,
        ir: irs.iter().sum::<f64>() / irs.len().max(1) as f64,
        rre_deg: mean(&|r| r.score.rre_deg),
        rte_m: mean(&|r| r.score.rte_m),
        median_time_ms,
        per_pair: records,
    }
}

/// Whether a pair counts for RR: all KITTI pairs; 3DMatch pairs with `j > i + 1`.
fn counts_for_rr(r: &PairRecord, kitti: bool) -> bool {
    use d3former_common::metrics::counts_for_recall;
    kitti
        || matches!((r.target.parse::<usize>(), r.source.parse::<usize>()), (Ok(i), Ok(j)) if counts_for_recall(i, j))
}

fn print_table(summary: &EvalSummary, kitti: bool) {
    let records = &summary.per_pair;
    let mut scenes: Vec<&str> = Vec::new();
    for r in records {
        if !scenes.contains(&r.scene.as_str()) {
            scenes.push(&r.scene);
        }
    }
    let mut err = std::io::stderr().lock();
    let _ = writeln!(
        err,
        "{:<28} {:>6} {:>7} {:>7} {:>7} {:>8} {:>8} {:>9}",
        "scene", "pairs", "FMR", "IR", "RR", "RRE deg", "RTE m", "median ms"
    );
    for scene in scenes {
        let rs: Vec<&PairRecord> = records.iter().filter(|r| r.scene == scene).collect();
        let irs: Vec<f64> = rs.iter().map(|r| r.ir).collect();
        let reg: Vec<&&PairRecord> = rs.iter().filter(|r| r.score.registered).collect();
        let rr_pairs: Vec<&&PairRecord> = rs.iter().filter(|r| counts_for_rr(r, kitti)).collect();
        let rr = rr_pairs.iter().filter(|r| r.score.registered).count() as f64
            / rr_pairs.len().max(1) as f64;
        let avg = |f: &dyn Fn(&PairRecord) -> Option<f64>| {
            let v: Vec<f64> = reg.iter().filter_map(|r| f(r)).collect();
            if v.is_empty() {
                f64::NAN
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        };
        let mut t: Vec<f64> = rs.iter().map(|r| r.time_ms).collect();
        t.sort_by(f64::total_cmp);
        let _ = writeln!(
            err,
            "{:<28} {:>6} {:>7.3} {:>7.3} {:>7.3} {:>8.3} {:>8.3} {:>9.1}",
            scene,
            rs.len(),
            feature_match_recall(&irs, 0.05),
            irs.iter().sum::<f64>() / irs.len().max(1) as f64,
            rr,
            avg(&|r| r.score.rre_deg),
            avg(&|r| r.score.rte_m),
            t[t.len() / 2],
        );
    }
    let nan = f64::NAN;
    let _ = writeln!(
        err,
        "{:<28} {:>6} {:>7.3} {:>7.3} {:>7.3} {:>8.3} {:>8.3} {:>9.1}   (RR over {} pairs{})",
        "mean",
        records.len(),
        summary.fmr,
        summary.ir,
        summary.recall.rr,
        summary.rre_deg.unwrap_or(nan),
        summary.rte_m.unwrap_or(nan),
        summary.median_time_ms,
        summary.recall.pairs,
        if kitti {
            ""
        } else {
            " with j > i+1, scene-averaged"
        },
    );
    if let (Some(pir), Some(kr)) = (summary.pir, &summary.kr) {
        let row = |v: &[f64]| -> String {
            v.iter()
                .map(|x| format!("{x:>6.3}"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        let counts: Vec<String> = KR_COUNTS.iter().map(|n| format!("{n:>6}")).collect();
        let _ = writeln!(
            err,
            "PIR {pir:.3}   keypoint repeatability at N = {}",
            counts.join(" ")
        );
        let _ = writeln!(err, "{:<41} {}", "  dense saliency", row(&kr.saliency));
        let _ = writeln!(err, "{:<41} {}", "  random keypoints", row(&kr.random));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use d3former_common::cloud::transform_point;
    use nalgebra::Matrix6;

    fn pair() -> EvalPair {
        let mut t = Transform::new_rotation(nalgebra::Vector3::new(0.1, -0.4, 0.3));
        t[(0, 3)] = 0.7;
        t[(2, 3)] = -1.2;
        EvalPair {
            scene: "s".into(),
            target_id: "0".into(),
            source_id: "6".into(),
            target_path: "t.npy".into(),
            source_path: "s.npy".into(),
            t_target_source: t,
            info: Matrix6::identity(),
        }
    }

    /// `score` and `recall` are flattened: `eval --json` keeps its flat keys, in their order.
    #[test]
    fn records_and_summaries_serialise_with_flat_keys_in_order() {
        let in_order = |json: String, keys: &[&str]| {
            let at: Vec<usize> = keys
                .iter()
                .map(|k| json.find(&format!("\"{k}\":")).expect(k))
                .collect();
            assert!(at.windows(2).all(|w| w[0] < w[1]), "{json}");
        };
        let t = pair().t_target_source;
        let rec = record(&pair(), Ok(t), 0.5, 3.0, false);
        assert!(rec.score.registered && rec.score.rmse2 == Some(0.0));
        in_order(
            serde_json::to_string(&rec).unwrap(),
            &[
                "scene",
                "target",
                "source",
                "registered",
                "rmse2",
                "rre_deg",
                "rte_m",
                "ir",
            ],
        );
        let failed = record(&pair(), Err(anyhow::anyhow!("no pose")), 0.0, 1.0, true);
        assert!(!failed.score.registered && failed.score.rre_deg.is_none());
        let recall = Recall::of(&[rec, failed], true);
        assert_eq!((recall.pairs, recall.registered, recall.rr), (2, 1, 0.5));
        in_order(
            serde_json::to_string(&recall).unwrap(),
            &["pairs", "registered", "rr", "rr_pairs"],
        );
    }

    /// Points of the turned source land, under the turned GT, where the unturned GT puts
    /// the unturned points; the turn depends on the seed and the pair's names only.
    #[test]
    fn the_turned_gt_maps_turned_points_where_the_gt_maps_the_originals() {
        let p = pair();
        let source = vec![[1.0f32, 2.0, 0.5], [1.5, 2.2, 0.7], [0.8, 1.1, 2.0]];
        let so3 = |seed| SourceTurns {
            seed,
            tilt_max_deg: None,
        };
        let lidar = |seed| SourceTurns {
            seed,
            tilt_max_deg: Some(5.0),
        };
        let m = source_turn(&p, &source, so3(7));
        assert_eq!(m, source_turn(&p, &source, so3(7)));
        assert_ne!(m, source_turn(&p, &source, so3(8)));
        for m in [m, source_turn(&p, &source, lidar(7))] {
            let turned = turned_pair(&p, &m).unwrap();
            let mut moved = source.clone();
            transform_points(&m, &mut moved);
            for (a, b) in source.iter().zip(&moved) {
                let (x, y) = (
                    transform_point(&p.t_target_source, a),
                    transform_point(&turned.t_target_source, b),
                );
                for k in 0..3 {
                    assert!((x[k] - y[k]).abs() < 1e-5, "{x:?} vs {y:?}");
                }
            }
            // The turn is about the source's centroid: the centroid stays.
            assert!((centroid(&moved) - centroid(&source)).norm() < 1e-5);
        }
        // LiDAR-like turns keep z within the tilt; over many seeds they reach large yaws.
        let mut largest_yaw = 0.0f64;
        for seed in 0..64 {
            let m = source_turn(&p, &source, lidar(seed));
            let r = m.fixed_view::<3, 3>(0, 0).into_owned();
            let z = r * nalgebra::Vector3::z();
            assert!(z.z.acos().to_degrees() <= 5.0 + 1e-9, "seed {seed}: {z:?}");
            let x = r * nalgebra::Vector3::x();
            largest_yaw = largest_yaw.max(x.y.atan2(x.x).to_degrees().abs());
        }
        assert!(largest_yaw > 150.0, "{largest_yaw}");
    }

    #[test]
    fn the_tilt_bound_is_degrees_in_range() {
        assert_eq!(tilt_degrees("5"), Ok(5.0));
        assert!(tilt_degrees("181")
            .unwrap_err()
            .contains("outside [0, 180]"));
        assert!(tilt_degrees("-1").is_err() && tilt_degrees("five").is_err());
        assert!(tilt_degrees("NaN").is_err());
    }
}
