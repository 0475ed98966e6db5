//! The sink stage: joins results by pair id, writes one line per pair to results.jsonl
//! (first result wins, so re-sent pairs never give a second line), tells the source which
//! pairs are done, and at the end prints the profile and writes the trace, the summary and
//! the MCAP.

use std::collections::{BTreeMap, HashSet, VecDeque};
use std::io::Write;
use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use d3former_common::Transform;
use d3former_msg::{now_ns, MsgError, MsgHeader, MsgKind, StageId, StageTime, TensorPublisher};

use crate::codec::{decode_result, send_empty, Envelope};
use crate::dag::{DONE, RESULTS};
use crate::fit_cache::FitCache;
use crate::mcap_io::{write_results_mcap, McapOutput, McapPair};
use crate::profile::{format_profile, pair_timings, profile};
use crate::results::{error_line, finished_pairs, ok_line, LinesWriter, PairTimings};
use crate::spec::Mode;
use crate::stage_ctx::{fatal, ids, StageCtx};
use crate::trace::write_trace;

/// Pairs whose timings the printed profile covers: all of a run up to this many, the last
/// this many of a longer stream (its steady state), so the sink's memory does not grow.
const PROFILE_WINDOW: usize = 1024;

/// Live mode: how long the sink waits for the first result before it ends the run.
const LIVE_FIRST_RESULT_MS: u64 = 60_000;

pub fn run(ctx: StageCtx) -> anyhow::Result<()> {
    let spec = ctx.spec.clone();
    let plan = &spec.plan;
    let results = ctx.subscriber(RESULTS)?;
    let done_pub = ctx.publisher(DONE)?;
    let mut file = LinesWriter::open(&spec.results_path).map_err(fatal)?;
    let mut done: HashSet<u64> = finished_pairs(&spec.results_path).into_iter().collect();
    ctx.ready()?;
    // Memory stays flat over a long stream: the profile keeps the last PROFILE_WINDOW pairs'
    // timings; the trails and poses of every pair only when a trace or an MCAP output asks
    // for them, the lines only for an MCAP output.
    let keep_all = spec.trace_path.is_some() || spec.mcap_path.is_some();
    let mut finished: VecDeque<(Vec<StageTime>, u64, PairTimings)> = VecDeque::new();
    let mut trails: Vec<(u64, Vec<StageTime>)> = Vec::new();
    let mut transforms: Vec<(u64, Transform)> = Vec::new();
    // Every planned pair's line, for the output MCAP's results channel.
    let mut lines: BTreeMap<u64, serde_json::Value> = BTreeMap::new();
    let keep_lines = spec.mcap_path.is_some();
    let mut last_result = Instant::now();
    let mut any_result = false;
    let (_, scene) = spec.register_options()?;
    let mut fits = FitCache::new(plan, scene.fitness_threshold_m());
    let names = (spec.options.method.name(), spec.options.estimator.name());
    let n = plan.pairs.len() as u64;
    let all_done = |done: &HashSet<u64>| (0..n).all(|p| done.contains(&p));
    while !all_done(&done) {
        if !ctx.wait(&[&results])? {
            ctx.log("stopped before every pair finished");
            break;
        }
        while let Some(msg) = results.receive()? {
            let sink_in = now_ns();
            let header: MsgHeader = *msg.header();
            let pair = header.pair_id;
            let planned = pair < n;
            if planned && done.contains(&pair) {
                // A re-sent pair that already has its line (or one a restarted sink found in
                // the file): tell the source again, its first `done` may have been lost.
                send_done(&done_pub, pair)?;
                continue;
            }
            let line = match msg.view() {
                Err(e) => error_line(plan, pair, &e.to_string()),
                Ok(view) if view.kind == MsgKind::Error => {
                    error_line(plan, pair, &view.error_text())
                }
                Ok(view) => match decode_result(&view) {
                    Err(e) => error_line(plan, pair, &e.to_string()),
                    Ok(r) => {
                        let t = pair_timings(header.times(), sink_in);
                        let fit = if planned {
                            fits.evaluate(pair as usize, &r.t_target_source)
                                .map_err(|e| format!("{e:#}"))
                        } else {
                            Err("not in the plan".to_string())
                        };
                        let line = ok_line(
                            plan,
                            pair,
                            names,
                            &r,
                            fit.as_ref().map_err(String::as_str),
                            &t,
                        );
                        if planned {
                            if keep_all {
                                trails.push((pair, header.times().to_vec()));
                                transforms.push((pair, r.t_target_source));
                            }
                            finished.push_back((header.times().to_vec(), sink_in, t));
                            if finished.len() > PROFILE_WINDOW {
                                finished.pop_front();
                            }
                        }
                        line
                    }
                },
            };
            file.append_value(&line).map_err(fatal)?;
            if planned && keep_lines {
                lines.insert(pair, line.clone());
            }
            last_result = Instant::now();
            any_result = true;
            if !planned {
                ctx.log(format!(
                    "{}: not in the plan, recorded as an error line",
                    ids(&header)
                ));
                continue;
            }
            done.insert(pair);
            send_done(&done_pub, pair)?;
        }
        // Live: the stream is over once results stop coming. Before the first one the
        // stages may still be starting (model loading, a loaded machine): a sink that gave
        // up after `live_idle_ms` then wrote every pair as dropped with none posed (seen at
        // load average 8 on 2 cores).
        let idle_ms = if any_result {
            spec.live_idle_ms
        } else {
            spec.live_idle_ms.max(LIVE_FIRST_RESULT_MS)
        };
        if spec.mode == Mode::Live && last_result.elapsed().as_millis() as u64 > idle_ms {
            break;
        }
    }
    if spec.mode == Mode::Live {
        for p in (0..n).filter(|p| !done.contains(p)) {
            let line = error_line(plan, p, "dropped (live mode: latest wins)");
            file.append_value(&line).map_err(fatal)?;
            if keep_lines {
                lines.insert(p, line);
            }
        }
    }
    // The outputs below can take a while for a long run: the watchdog should hear from us.
    ctx.beat();
    let prof = profile(finished.make_contiguous());
    print!("{}", format_profile(&prof));
    std::io::stdout().flush()?;
    std::fs::write(&spec.summary_path, serde_json::to_string_pretty(&prof)?)
        .with_context(|| format!("write {}", spec.summary_path.display()))
        .map_err(fatal)?;
    if let Some(path) = &spec.trace_path {
        write_trace(path, &trails).map_err(fatal)?;
    }
    if let Some(path) = &spec.mcap_path {
        ctx.beat();
        write_mcap(path, &spec, &lines, &transforms).map_err(fatal)?;
    }
    Ok(())
}

/// Tells the source that `pair` has its line (an empty `Done` message with its id).
fn send_done(done_pub: &TensorPublisher, pair: u64) -> Result<(), MsgError> {
    let base = MsgHeader {
        pair_id: pair,
        ..Default::default()
    };
    let env = Envelope {
        base: &base,
        kind: MsgKind::Done,
        sender: StageId::Sink,
        time: None,
    };
    send_empty(done_pub, env)
}

/// The model a run used, for the output MCAP's metadata.
fn model_id(spec: &crate::spec::RunSpec) -> anyhow::Result<String> {
    use d3former_model::{default_preset, Method};
    let (o, scene) = spec.register_options()?;
    if o.method != Method::Learned {
        return Ok(format!("{} (no learned model)", o.method));
    }
    Ok(match (&o.model, &o.preset) {
        (Some(m), _) => m.display().to_string(),
        (None, Some(p)) => format!("embedded, preset {p}"),
        (None, None) => format!(
            "embedded, preset {} (the default for {})",
            default_preset(scene),
            scene.name()
        ),
    })
}

/// Writes the output MCAP; with `--clouds` the pair's clouds are read again.
fn write_mcap(
    path: &Path,
    spec: &crate::spec::RunSpec,
    lines: &BTreeMap<u64, serde_json::Value>,
    transforms: &[(u64, Transform)],
) -> anyhow::Result<()> {
    let plan = &spec.plan;
    let by_pair: BTreeMap<u64, Transform> = transforms.iter().copied().collect();
    let mut loader = crate::cloud_loader::CloudLoader::new(plan);
    let mut loaded = Vec::new();
    for (&pair, _) in lines.iter() {
        let p = &plan.pairs[pair as usize];
        let clouds = match (spec.mcap_clouds, by_pair.contains_key(&pair)) {
            (true, true) => Some((loader.load(p.target)?, loader.load(p.source)?)),
            _ => None,
        };
        loaded.push(clouds);
    }
    // Files carry no time: scan i is at i seconds.
    let stamp = |c: usize| plan.clouds[c].stamp_ns.unwrap_or(c as u64 * 1_000_000_000);
    let pairs: Vec<McapPair<'_>> = lines
        .iter()
        .zip(&loaded)
        .map(|((&pair, line), clouds)| {
            let p = &plan.pairs[pair as usize];
            McapPair {
                line,
                transform: by_pair.get(&pair).copied(),
                target_frame: &plan.clouds[p.target].name,
                source_frame: &plan.clouds[p.source].name,
                stamp_ns: stamp(p.source),
                clouds: clouds.as_ref().map(|(t, s)| (t, s)),
            }
        })
        .collect();
    let mut metadata = BTreeMap::new();
    metadata.insert("config".to_string(), spec.config_json.clone());
    metadata.insert("model".to_string(), model_id(spec)?);
    metadata.insert("options".to_string(), serde_json::to_string(&spec.options)?);
    metadata.insert("version".to_string(), env!("CARGO_PKG_VERSION").to_string());
    let out = McapOutput {
        metadata,
        with_clouds: spec.mcap_clouds,
        path,
    };
    write_results_mcap(&out, &pairs)?;
    Ok(())
}
