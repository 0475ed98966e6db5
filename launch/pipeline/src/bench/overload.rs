//! `d3former bench overload`: the FPFH pipeline fed faster than it can go, a scan folder
//! replayed at `--rate-hz` (a sensor), sampling every second the memory of every process and
//! the pipeline's `/dev/shm` use. In `live` mode stale frames are dropped (latest wins) and
//! counted; in `lossless` mode the source's window holds it back, nothing is lost, and the
//! run takes as long as the pipeline needs. Either way memory must stay flat.

use std::path::PathBuf;
use std::time::Duration;

use super::soak::{frame_folder, run_sampled, small_clouds, tally, Sample};
use crate::config::PipelineConfig;
use crate::spec::Mode;

#[derive(Clone, Debug)]
pub struct OverloadRequest {
    pub rate_hz: f64,
    /// Seconds of input at `rate_hz` (`rate_hz * seconds` pairs).
    pub seconds: f64,
    pub mode: Mode,
    pub dir: PathBuf,
    pub config: PipelineConfig,
    pub clouds: usize,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct OverloadReport {
    pub mode: String,
    pub rate_hz: f64,
    pub pairs: usize,
    pub wall_s: f64,
    pub samples: Vec<Sample>,
    /// Planned pairs with a line; of them with a pose, dropped as stale (live), other errors.
    pub lines_planned: usize,
    pub posed: usize,
    pub dropped: usize,
    pub failed: usize,
    pub duplicates: usize,
}

pub fn run(req: &OverloadRequest) -> anyhow::Result<OverloadReport> {
    anyhow::ensure!(
        req.rate_hz > 0.0 && req.seconds > 0.0,
        "--rate-hz and --seconds must be positive"
    );
    let pairs = (req.rate_hz * req.seconds).round().max(1.0) as usize;
    let clouds = small_clouds(&req.dir, req.clouds.max(2), 1)?;
    let frames = frame_folder(&req.dir, pairs + 1, &clouds)?;
    let out = req.dir.join(format!("out-{}", req.mode.as_str()));
    let results = out.join("results.jsonl");
    let config = PipelineConfig {
        rate_hz: Some(req.rate_hz),
        ..req.config.clone()
    };
    let (samples, wall_s) = run_sampled(config, frames, &out, req.mode, Duration::from_secs(1))?;
    let t = tally(&results)?;
    Ok(OverloadReport {
        mode: req.mode.as_str().to_string(),
        rate_hz: req.rate_hz,
        pairs,
        wall_s,
        samples,
        lines_planned: t.planned.len(),
        posed: t.posed,
        dropped: t.dropped,
        failed: t.failed,
        duplicates: t.duplicates,
    })
}

pub fn format_report(r: &OverloadReport, every_s: usize) -> String {
    let mut s = format!(
        "overload ({} mode): {} pairs offered at {:.0} Hz, run {:.1} s; lines for {} planned pairs: {} posed, {} dropped as stale, {} failed, {} duplicates\n",
        r.mode, r.pairs, r.rate_hz, r.wall_s, r.lines_planned, r.posed, r.dropped, r.failed, r.duplicates
    );
    s.push_str(
        "    t s   lines   RSS MB (all)   shm files   shm MB (resident)   largest process (RSS MB)\n",
    );
    let every = every_s.max(1);
    let rows = r
        .samples
        .iter()
        .enumerate()
        .filter(|(i, _)| (i + 1) % every == 0 || i + 1 == r.samples.len())
        .map(|(_, m)| m);
    for m in rows {
        let (name, max) = m
            .rss_kb_by_process
            .iter()
            .max_by_key(|(_, kb)| **kb)
            .map(|(n, kb)| (n.as_str(), *kb))
            .unwrap_or(("-", 0));
        s.push_str(&format!(
            "{:>7.1} {:>7} {:>14.1} {:>11} {:>8.2} ({:>7.2})   {name} ({:.1})\n",
            m.t_s,
            m.pairs_done,
            m.rss_kb as f64 / 1024.0,
            m.shm_files,
            m.shm_bytes as f64 / (1024.0 * 1024.0),
            m.shm_resident_bytes as f64 / (1024.0 * 1024.0),
            max as f64 / 1024.0
        ));
    }
    s
}
