//! `d3former bench soak`: a long stream of small clouds through the FPFH pipeline, sampling
//! every second the resident memory and open file descriptors of the launcher and every
//! stage process and the pipeline's `/dev/shm` use, to show that none of them grows with the
//! number of pairs (a leak of memory, of files, or of shared-memory segments would).
//!
//! The stream is a scan folder of `pairs + 1` frames, symlinks cycling over a few small
//! clouds (synthetic indoor fragments on a 10 cm grid), so consecutive frames overlap except
//! where the cycle wraps (that pair fails RANSAC and gets its error line, as any pair may).

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use d3former_common::geometry::voxel_downsample;
use d3former_common::PointCloud;

use super::pipeline::synthetic_scans;
use crate::config::PipelineConfig;
use crate::launcher::{launch, LaunchRequest};
use crate::spec::Mode;
use crate::supervisor::{pids_path, PidsFile};

/// What to run.
#[derive(Clone, Debug)]
pub struct SoakRequest {
    pub pairs: usize,
    /// Scratch folder: the small clouds, the frame folder, the results.
    pub dir: PathBuf,
    pub config: PipelineConfig,
    /// Distinct small clouds the frames cycle over.
    pub clouds: usize,
    pub sample_every: Duration,
}

/// One sample of the running pipeline.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Sample {
    pub t_s: f64,
    /// Lines in results.jsonl.
    pub pairs_done: usize,
    /// Resident memory of the launcher and every stage process, summed.
    pub rss_kb: u64,
    /// Open file descriptors of the same processes, summed.
    pub fds: usize,
    /// The pipeline's `/dev/shm` files: how many, and their summed size. A leak of shared
    /// memory grows these.
    pub shm_files: usize,
    pub shm_bytes: u64,
    /// Pages of those files that are backed by memory (touched at least once), in bytes.
    /// Grows towards `shm_bytes` as the stream reaches sample slots it had not used yet, so
    /// it is no leak signal.
    pub shm_resident_bytes: u64,
    pub processes: usize,
    /// Resident memory per process (`launcher`, `<stage>.<replica>`).
    pub rss_kb_by_process: std::collections::BTreeMap<String, u64>,
}

/// What was measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SoakReport {
    pub pairs: usize,
    pub wall_s: f64,
    pub samples: Vec<Sample>,
    /// Planned pairs with a line, lines with a pose, lines in all, pairs seen twice.
    pub lines_planned: usize,
    pub lines_posed: usize,
    pub lines_total: usize,
    pub duplicates: usize,
}

/// `k` small clouds (synthetic fragments on a 10 cm grid) as `.npy` files, made once.
pub(super) fn small_clouds(dir: &Path, k: usize, seed: u64) -> anyhow::Result<Vec<PathBuf>> {
    let small = dir.join(format!("small-{k}-s{seed}"));
    let done = small.join("done");
    let paths: Vec<PathBuf> = (0..k).map(|i| small.join(format!("c{i:03}.npy"))).collect();
    if done.is_file() {
        return Ok(paths);
    }
    let scans = synthetic_scans(&dir.join(format!("fragments-{k}-s{seed}")), k, seed)?;
    std::fs::create_dir_all(&small).with_context(|| format!("create {}", small.display()))?;
    for (i, out) in paths.iter().enumerate() {
        let from = scans.join(format!("frame_{i:05}.ply"));
        let cloud = d3former_common::io::read_cloud(&from)?;
        let grid = voxel_downsample(&cloud.points, 0.1)?;
        d3former_common::io::write_npy_cloud(out, &PointCloud::new(grid.points))?;
    }
    std::fs::write(&done, format!("{k} clouds, seed {seed}\n"))?;
    Ok(paths)
}

/// A folder of `frames` frames cycling over `clouds` (symlinks).
pub(super) fn frame_folder(
    dir: &Path,
    frames: usize,
    clouds: &[PathBuf],
) -> anyhow::Result<PathBuf> {
    let folder = dir.join(format!("frames-{frames}-of-{}", clouds.len()));
    if folder.join("frame_0000000.npy").exists()
        && folder.join(format!("frame_{:07}.npy", frames - 1)).exists()
        && !folder.join(format!("frame_{frames:07}.npy")).exists()
    {
        return Ok(folder);
    }
    let _ = std::fs::remove_dir_all(&folder);
    std::fs::create_dir_all(&folder).with_context(|| format!("create {}", folder.display()))?;
    for i in 0..frames {
        let link = folder.join(format!("frame_{i:07}.npy"));
        std::os::unix::fs::symlink(&clouds[i % clouds.len()], &link)
            .with_context(|| format!("link {}", link.display()))?;
    }
    Ok(folder)
}

fn status_kb(pid: u32, key: &str) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = text.lines().find(|l| l.starts_with(key))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn fd_count(pid: u32) -> Option<usize> {
    Some(std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count())
}

/// The pipeline's `/dev/shm` files: count, summed size, summed resident bytes.
fn shm_use(pipeline: &str) -> (usize, u64, u64) {
    use std::os::unix::fs::MetadataExt;
    let prefix = format!("d3f_{pipeline}_");
    let Ok(dir) = std::fs::read_dir("/dev/shm") else {
        return (0, 0, 0);
    };
    dir.flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .filter_map(|e| e.metadata().ok())
        .fold((0, 0, 0), |(n, size, resident), m| {
            (n + 1, size + m.len(), resident + m.blocks() * 512)
        })
}

fn count_lines(path: &Path) -> usize {
    std::fs::read(path)
        .map(|b| b.iter().filter(|&&c| c == b'\n').count())
        .unwrap_or(0)
}

/// One sample, or `None` while the pids file is not there yet.
pub(super) fn sample(results: &Path, start: Instant) -> Option<Sample> {
    let pids: PidsFile =
        serde_json::from_str(&std::fs::read_to_string(pids_path(results)).ok()?).ok()?;
    let mut all = vec![("launcher".to_string(), std::process::id())];
    all.extend(
        pids.stages
            .iter()
            .map(|s| (format!("{}.{}", s.stage, s.replica), s.pid)),
    );
    let (mut rss_kb, mut fds, mut processes) = (0, 0, 0);
    let mut rss_kb_by_process = std::collections::BTreeMap::new();
    for (name, pid) in all {
        if let (Some(r), Some(f)) = (status_kb(pid, "VmRSS:"), fd_count(pid)) {
            (rss_kb, fds, processes) = (rss_kb + r, fds + f, processes + 1);
            rss_kb_by_process.insert(name, r);
        }
    }
    let (shm_files, shm_bytes, shm_resident_bytes) = shm_use(&pids.pipeline);
    Some(Sample {
        t_s: start.elapsed().as_secs_f64(),
        pairs_done: count_lines(results),
        rss_kb,
        fds,
        shm_files,
        shm_bytes,
        shm_resident_bytes,
        processes,
        rss_kb_by_process,
    })
}

/// Runs the pipeline on `input` (results in `out`) in a thread and samples it every
/// `every` until it ends; the samples and the wall time.
pub(super) fn run_sampled(
    config: PipelineConfig,
    input: PathBuf,
    out: &Path,
    mode: Mode,
    every: Duration,
) -> anyhow::Result<(Vec<Sample>, f64)> {
    let results = out.join("results.jsonl");
    let launch_req = LaunchRequest {
        config,
        input,
        output: out.to_path_buf(),
        mode,
        trace: None,
        kitti_split: "test".into(),
        inputs: Default::default(),
        force: true,
        progress: false,
    };
    let start = Instant::now();
    let worker = std::thread::spawn(move || launch(&launch_req).map(|_| ()));
    let mut samples = Vec::new();
    // Ticks, not samples, set the next wake-up: until the stages' pids are known there is
    // no sample, and counting samples would poll without sleeping through the start (CPU
    // the starting stages need).
    let mut tick = 0u32;
    while !worker.is_finished() {
        if let Some(s) = sample(&results, start) {
            samples.push(s);
        }
        tick += 1;
        let next = start + every * tick;
        while Instant::now() < next && !worker.is_finished() {
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    worker
        .join()
        .map_err(|_| anyhow::anyhow!("the launcher thread panicked"))??;
    Ok((samples, start.elapsed().as_secs_f64()))
}

pub fn run(req: &SoakRequest) -> anyhow::Result<SoakReport> {
    anyhow::ensure!(
        req.pairs >= 1 && req.clouds >= 2,
        "--pairs >= 1 and --clouds >= 2"
    );
    let clouds = small_clouds(&req.dir, req.clouds, 1)?;
    let frames = frame_folder(&req.dir, req.pairs + 1, &clouds)?;
    let out = req.dir.join("out");
    let results = out.join("results.jsonl");
    let (samples, wall_s) = run_sampled(
        req.config.clone(),
        frames,
        &out,
        Mode::Lossless,
        req.sample_every,
    )?;
    let t = tally(&results)?;
    Ok(SoakReport {
        pairs: req.pairs,
        wall_s,
        samples,
        lines_planned: t.planned.len(),
        lines_posed: t.posed,
        lines_total: t.total,
        duplicates: t.duplicates,
    })
}

/// What a run's `results.jsonl` holds.
#[derive(Debug, Default)]
pub(super) struct Tally {
    /// Every line.
    pub total: usize,
    /// The planned pairs that have a line (lines marked `unplanned` are not counted below).
    pub planned: HashSet<u64>,
    /// Second and later lines of a planned pair (not counted below either).
    pub duplicates: usize,
    /// First lines with a pose, with a "dropped ..." error (live mode's stale frames), with
    /// any other error.
    pub posed: usize,
    pub dropped: usize,
    pub failed: usize,
}

pub(super) fn tally(results: &Path) -> anyhow::Result<Tally> {
    let text =
        std::fs::read_to_string(results).with_context(|| format!("read {}", results.display()))?;
    let mut t = Tally::default();
    for line in text.lines() {
        t.total += 1;
        let v: serde_json::Value = serde_json::from_str(line)
            .with_context(|| format!("bad line in {}: {line}", results.display()))?;
        if v.get("unplanned").is_some() {
            continue;
        }
        if let Some(p) = v["pair"].as_u64() {
            if !t.planned.insert(p) {
                t.duplicates += 1;
                continue;
            }
        }
        match v.get("error").and_then(|e| e.as_str()) {
            None => t.posed += 1,
            Some(e) if e.starts_with("dropped") => t.dropped += 1,
            Some(_) => t.failed += 1,
        }
    }
    Ok(t)
}

/// The samples taken first at or after every `every` pairs (and the last one).
pub fn milestones(samples: &[Sample], every: usize) -> Vec<&Sample> {
    let mut out: Vec<&Sample> = Vec::new();
    let mut next = every.max(1);
    for s in samples {
        if s.pairs_done >= next {
            out.push(s);
            while next <= s.pairs_done {
                next += every.max(1);
            }
        }
    }
    if let Some(last) = samples.last() {
        if out.last().map(|s| s.t_s) != Some(last.t_s) {
            out.push(last);
        }
    }
    out
}

pub fn format_report(r: &SoakReport, every: usize) -> String {
    let mut s = format!(
        "soak: {} pairs in {:.1} s ({:.1} pairs/s); lines {} for {} planned pairs ({} with a pose), {} duplicates\n",
        r.pairs,
        r.wall_s,
        r.pairs as f64 / r.wall_s.max(1e-9),
        r.lines_total,
        r.lines_planned,
        r.lines_posed,
        r.duplicates
    );
    let rows = milestones(&r.samples, every);
    let names: Vec<String> = rows
        .last()
        .map(|m| m.rss_kb_by_process.keys().cloned().collect())
        .unwrap_or_default();
    s.push_str(
        "pairs done     t s   RSS MB (all)   open fds   shm files   shm MB (resident)   processes",
    );
    for n in &names {
        s.push_str(&format!(" {n:>10}"));
    }
    s.push('\n');
    for m in rows {
        s.push_str(&format!(
            "{:>10} {:>7.1} {:>14.1} {:>10} {:>11} {:>8.2} ({:>7.2}) {:>11}",
            m.pairs_done,
            m.t_s,
            m.rss_kb as f64 / 1024.0,
            m.fds,
            m.shm_files,
            m.shm_bytes as f64 / (1024.0 * 1024.0),
            m.shm_resident_bytes as f64 / (1024.0 * 1024.0),
            m.processes
        ));
        for n in &names {
            let mb = m
                .rss_kb_by_process
                .get(n)
                .map_or(0.0, |&k| k as f64 / 1024.0);
            s.push_str(&format!(" {mb:>10.1}"));
        }
        s.push('\n');
    }
    s.push_str("(the per-process columns are RSS MB)\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(t_s: f64, pairs_done: usize) -> Sample {
        Sample {
            t_s,
            pairs_done,
            rss_kb: 0,
            fds: 0,
            shm_files: 0,
            shm_bytes: 0,
            shm_resident_bytes: 0,
            processes: 0,
            rss_kb_by_process: Default::default(),
        }
    }

    #[test]
    fn milestones_take_the_first_sample_past_each_step_and_the_last() {
        let s = [
            at(0.0, 0),
            at(1.0, 90),
            at(2.0, 130),
            at(3.0, 250),
            at(4.0, 260),
        ];
        let m: Vec<usize> = milestones(&s, 100).iter().map(|s| s.pairs_done).collect();
        assert_eq!(m, vec![130, 250, 260]);
    }
}
