//! Chrome trace events (open in Perfetto / chrome://tracing): one track per stage process,
//! one slice per frame per stage.

use std::collections::{BTreeMap, BTreeSet, HashSet};
use std::path::Path;

use anyhow::Context;
use d3former_msg::{StageId, StageTime, LINK_CHANNELS};
use serde_json::{json, Value};

use super::link::LinkReport;
use super::profile::label;

/// Trace JSON for the trails of finished pairs (`(pair id, trail)`).
pub fn trace_json(pairs: &[(u64, Vec<StageTime>)]) -> Value {
    let mut events = Vec::new();
    let mut seen = HashSet::new();
    let mut tracks = BTreeSet::new();
    let t0 = pairs
        .iter()
        .flat_map(|(_, t)| t.iter().map(|s| s.t_in_ns))
        .min()
        .unwrap_or(0);
    for (pair, trail) in pairs {
        for s in trail {
            if s.t_out_ns <= s.t_in_ns || !seen.insert((s.stage, s.replica, s.t_in_ns)) {
                continue;
            }
            tracks.insert((s.stage, s.replica));
            events.push(json!({
                "name": format!("{} (pair {pair})", label(s)),
                "cat": "stage",
                "ph": "X",
                "ts": (s.t_in_ns - t0) as f64 / 1e3,
                "dur": (s.t_out_ns - s.t_in_ns) as f64 / 1e3,
                "pid": s.stage * 100 + s.replica as u32,
                "tid": 0,
                "args": {"pair": pair},
            }));
        }
    }
    for (stage, replica) in tracks {
        let name = StageId::from_id(stage).map_or("unknown", |s| s.name());
        let track = if stage == StageId::Link as u32 {
            // A link's entries name their channel in the replica field.
            let channel = LINK_CHANNELS.get(replica as usize).unwrap_or(&"unknown");
            format!("link {channel} (between hosts)")
        } else {
            format!("{name} #{replica}")
        };
        events.push(json!({
            "name": "process_name", "ph": "M", "pid": stage * 100 + replica as u32,
            "args": {"name": track},
        }));
    }
    json!({ "traceEvents": events, "displayTimeUnit": "ms" })
}

pub fn write_trace(path: &Path, pairs: &[(u64, Vec<StageTime>)]) -> anyhow::Result<()> {
    let text = serde_json::to_string(&trace_json(pairs))?;
    std::fs::write(path, text).with_context(|| format!("write trace {}", path.display()))
}

/// Labels each link's track in the trace at `path` with what the launcher's link ends
/// counted (`fedl in from b: 8 frames, 3.86 MB`): the sink writes the trace from the
/// messages' timing trails, which carry no byte counts.
pub fn label_link_tracks(path: &Path, links: &[LinkReport]) -> anyhow::Result<()> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("read trace {}", path.display()))?;
    let mut trace: Value =
        serde_json::from_str(&text).with_context(|| format!("parse trace {}", path.display()))?;
    let mut labels: BTreeMap<u32, Vec<String>> = BTreeMap::new();
    for l in links {
        let Some(c) = LINK_CHANNELS.iter().position(|c| *c == l.channel) else {
            continue;
        };
        labels
            .entry(StageId::Link as u32 * 100 + c as u32)
            .or_default()
            .push(format!(
                "{}: {} frames, {:.2} MB",
                l.what,
                l.frames,
                l.bytes as f64 / 1e6
            ));
    }
    if let Some(events) = trace["traceEvents"].as_array_mut() {
        for (pid, l) in labels {
            events.push(json!({
                "name": "process_labels", "ph": "M", "pid": pid,
                "args": {"labels": l.join("; ")},
            }));
        }
    }
    std::fs::write(path, serde_json::to_string(&trace)?)
        .with_context(|| format!("write trace {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_slice_per_stage_work_and_one_track_per_process() {
        let d = |t_in_ns| StageTime {
            stage: StageId::Describe as u32,
            role: 1,
            replica: 0,
            t_in_ns,
            t_out_ns: t_in_ns + 5000,
        };
        // the shared cloud's describe (t_in 1000) appears in both pairs' trails: one slice
        let v = trace_json(&[(0, vec![d(0), d(1000)]), (1, vec![d(1000), d(9000)])]);
        let ev = v["traceEvents"].as_array().unwrap();
        let slices = ev.iter().filter(|e| e["ph"] == "X").count();
        let tracks = ev.iter().filter(|e| e["ph"] == "M").count();
        assert_eq!((slices, tracks), (3, 1));
        assert_eq!(ev[1]["ts"], 1.0);
        assert_eq!(ev[1]["dur"], 5.0);
    }
}
