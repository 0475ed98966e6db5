//! `d3former bench scale`: how each stage's time and the peak memory grow with the scan.
//!
//! The pair (default: the real 3DMatch pair in `shared/data`) is tiled `k` times side by
//! side ([`tile::tile`]: copies `--spacing` metres apart, the ground truth unchanged),
//! each size is registered in a fresh child process (`bench scale-run`, hidden) whose peak
//! RSS comes from `wait4`, and the table gives per-stage wall times (the registration's
//! own `Timings`), the exponent `a` of `time ~ n^a` fitted per stage, and the pose error.

mod child;
mod fit;
mod table;
mod tile;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use anyhow::Context;
use d3former_common::io::{read_cloud, read_transform};
use d3former_pose::Estimator;

use crate::choices::{FrontEndArgs, RansacArgs};

pub use child::ScaleSample;
pub use fit::growth_exponent;
pub use tile::{tile, Tiling};

use d3former_model::{Method, RegisterOptions, Scene};

/// Registration options shared by `bench scale` and its child runs.
#[derive(clap::Args, Debug, Clone)]
pub struct ScaleOptions {
    /// Ground truth T_target_source (keeps the tiled pair registrable and gives RRE / RTE);
    /// default: `T_target_source.txt` beside the default pair.
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// Distance between neighbouring copies (metres).
    #[arg(long, default_value_t = 10.0)]
    pub spacing: f64,
    /// Pose estimator.
    #[arg(long, default_value = "ransac", value_parser = ["lgr", "svd", "ransac"])]
    pub estimator: String,
    #[command(flatten)]
    pub ransac: RansacArgs,
    /// Learned: Table 1 sample count.
    #[arg(long, default_value_t = 5000)]
    pub samples: usize,
    #[command(flatten)]
    pub front_end: FrontEndArgs,
}

impl ScaleOptions {
    fn to_args(&self) -> Vec<String> {
        let mut a = vec![
            format!("--spacing={}", self.spacing),
            format!("--estimator={}", self.estimator),
            format!("--ransac-iters={}", self.ransac.ransac_iters),
            format!("--seed={}", self.ransac.seed),
            format!("--samples={}", self.samples),
        ];
        let path = |p: &Path| p.to_string_lossy().into_owned();
        if let Some(g) = &self.gt {
            a.push(format!("--gt={}", path(g)));
        }
        let front = &self.front_end;
        if let Some(m) = &front.learned.model {
            a.push(format!("--model={}", path(m)));
        }
        if let Some(p) = &front.learned.preset {
            a.push(format!("--preset={p}"));
        }
        if let Some(n) = front.max_superpoints {
            a.push(format!("--max-superpoints={n}"));
        }
        a.push(format!("--fpfh-nn={}", front.fpfh_nn.name()));
        a
    }

    fn register_options(&self, method: Method, scene: Scene) -> anyhow::Result<RegisterOptions> {
        let ransac_iters = self.ransac.iters()?;
        anyhow::ensure!(
            self.spacing.is_finite() && self.spacing > 0.0,
            "--spacing must be positive, got {}",
            self.spacing
        );
        Ok(RegisterOptions {
            method,
            estimator: self.estimator.parse::<Estimator>()?,
            scene: Some(scene),
            ransac_iters,
            seed: self.ransac.seed,
            samples: self.samples,
            ..self.front_end.options()
        })
    }
}

#[derive(clap::Args, Debug)]
pub struct ScaleArgs {
    /// Source cloud (default: the real 3DMatch pair `shared/data/real/3dmatch-redkitchen-0-6`).
    pub source: Option<PathBuf>,
    /// Target cloud (default: the same real pair's target).
    pub target: Option<PathBuf>,
    /// Comma-separated methods, each its own table.
    #[arg(long, value_delimiter = ',', default_value = "fpfh")]
    pub method: Vec<String>,
    /// Comma-separated tiling factors k.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "1,2,4,8",
        conflicts_with = "points"
    )]
    pub tiles: Vec<usize>,
    /// Comma-separated total point counts (source + target) instead of `--tiles`.
    #[arg(long, value_delimiter = ',')]
    pub points: Option<Vec<usize>>,
    /// Runs per size; the one with the median total is shown.
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Also write every run as JSON lines here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    #[command(flatten)]
    pub opts: ScaleOptions,
}

/// The hidden child: one tiled registration, one JSON line.
#[derive(clap::Args, Debug)]
pub struct ScaleRunArgs {
    pub source: PathBuf,
    pub target: PathBuf,
    #[arg(long)]
    pub method: String,
    #[arg(long, conflicts_with = "points")]
    pub tiles: Option<usize>,
    #[arg(long)]
    pub points: Option<usize>,
    #[command(flatten)]
    pub opts: ScaleOptions,
}

/// The real 3DMatch pair, looked for in `shared/data` above the working directory and
/// above the executable.
fn default_pair() -> anyhow::Result<(PathBuf, PathBuf, PathBuf)> {
    let rel = Path::new("shared/data/real/3dmatch-redkitchen-0-6");
    let starts = [std::env::current_dir().ok(), std::env::current_exe().ok()];
    for start in starts.into_iter().flatten() {
        for dir in start.ancestors() {
            let cand = dir.join(rel);
            if cand.is_dir() {
                return Ok((
                    cand.join("source_cloud_bin_6.npy"),
                    cand.join("target_cloud_bin_0.npy"),
                    cand.join("T_target_source.txt"),
                ));
            }
        }
    }
    anyhow::bail!(
        "no SOURCE TARGET given and {} not found above the working directory",
        rel.display()
    )
}

/// Peak RSS (MB) and exit status of a finished child, from `wait4`.
fn wait_with_rss(pid: u32) -> anyhow::Result<(f64, i32)> {
    let mut status = 0i32;
    // SAFETY: an all-zero rusage is a valid value; wait4 fills it for our own child `pid`.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `pid` is a child of this process that nobody else waits for.
    let r = unsafe { libc::wait4(pid as libc::pid_t, &mut status, 0, &mut ru) };
    anyhow::ensure!(
        r == pid as libc::pid_t,
        "wait4 on the child {pid}: {}",
        std::io::Error::last_os_error()
    );
    let code = if libc::WIFEXITED(status) {
        libc::WEXITSTATUS(status)
    } else {
        -1
    };
    // Linux reports ru_maxrss in KiB.
    Ok((ru.ru_maxrss as f64 / 1024.0, code))
}

fn run_child(
    exe: &Path,
    src: &Path,
    tgt: &Path,
    method: &str,
    size: (&str, usize),
    opts: &ScaleOptions,
) -> anyhow::Result<ScaleSample> {
    let mut cmd = Command::new(exe);
    cmd.args(["bench", "scale-run"])
        .arg(src)
        .arg(tgt)
        .arg(format!("--method={method}"))
        .arg(format!("--{}={}", size.0, size.1));
    cmd.args(opts.to_args())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let mut child = cmd.spawn().context("starting the bench child")?;
    let mut out = String::new();
    let mut err = String::new();
    use std::io::Read;
    // The child prints one line; stderr stays small (errors only).
    child
        .stdout
        .take()
        .context("child stdout")?
        .read_to_string(&mut out)?;
    child
        .stderr
        .take()
        .context("child stderr")?
        .read_to_string(&mut err)?;
    let (rss, code) = wait_with_rss(child.id())?;
    anyhow::ensure!(
        code == 0,
        "{method} at {}={}: the child exited with {code}: {}",
        size.0,
        size.1,
        err.trim()
    );
    let mut s: ScaleSample =
        serde_json::from_str(out.trim()).with_context(|| format!("the child's output {out:?}"))?;
    s.peak_rss_mb = rss;
    Ok(s)
}

pub fn run(args: ScaleArgs) -> anyhow::Result<()> {
    let mut opts = args.opts.clone();
    let (src, tgt) = match (&args.source, &args.target) {
        (Some(s), Some(t)) => (s.clone(), t.clone()),
        (None, None) => {
            let (s, t, gt) = default_pair()?;
            if opts.gt.is_none() && gt.is_file() {
                opts.gt = Some(gt);
            }
            (s, t)
        }
        _ => anyhow::bail!("give both SOURCE and TARGET, or neither (the default pair)"),
    };
    anyhow::ensure!(args.repeat >= 1, "--repeat must be at least 1");
    let sizes: Vec<(&str, usize)> = match &args.points {
        Some(p) => p.iter().map(|&n| ("points", n)).collect(),
        None => args.tiles.iter().map(|&k| ("tiles", k)).collect(),
    };
    anyhow::ensure!(
        sizes.iter().all(|s| s.1 >= 1),
        "every tiling factor / point count must be at least 1"
    );
    let exe = std::env::current_exe()?;
    let mut log = match &args.json {
        Some(p) => {
            Some(std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?)
        }
        None => None,
    };
    println!(
        "pair: {} -> {} ({} runs per size, the median total shown)",
        src.display(),
        tgt.display(),
        args.repeat
    );
    for method in &args.method {
        let _: Method = method.parse()?;
        let mut rows = Vec::new();
        for &size in &sizes {
            let mut runs = Vec::new();
            for _ in 0..args.repeat {
                let s = run_child(&exe, &src, &tgt, method, size, &opts)?;
                if let Some(f) = log.as_mut() {
                    use std::io::Write;
                    writeln!(
                        f,
                        "{}",
                        serde_json::json!({"method": method, "size": size.1, "sample": s})
                    )?;
                }
                runs.push(s);
            }
            runs.sort_by(|a, b| a.total_ms.total_cmp(&b.total_ms));
            let median = runs.swap_remove(runs.len() / 2);
            rows.push((size.1, median));
        }
        print!("{}", table::format(method, &rows));
    }
    Ok(())
}

/// The child's side: load, tile, register, print one JSON line.
pub fn run_one(args: ScaleRunArgs) -> anyhow::Result<()> {
    let method: Method = args.method.parse()?;
    let source = read_cloud(&args.source)?;
    let target = read_cloud(&args.target)?;
    let t_gt = args.opts.gt.as_ref().map(read_transform).transpose()?;
    // The scene kind of the pair itself: the tiled scene is wider but no less indoor.
    let scene = Scene::detect(&source, &target);
    let tiling = match (args.tiles, args.points) {
        (_, Some(n)) => Tiling::Points(n),
        (k, None) => Tiling::Copies(k.unwrap_or(1).max(1)),
    };
    let (s, t) = tile(&source, &target, t_gt.as_ref(), tiling, args.opts.spacing);
    let opts = args.opts.register_options(method, scene)?;
    let sample = child::measure(&s, &t, &opts, scene, t_gt.as_ref())?;
    println!("{}", serde_json::to_string(&sample)?);
    Ok(())
}
