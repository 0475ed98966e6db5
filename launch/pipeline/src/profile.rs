//! Per-stage profile from the timing trails the messages carry: compute (t_out - t_in) and
//! queue wait (t_in minus the latest t_out of the entries it depended on) per stage, end to
//! end latency, throughput, and the stage that bounds throughput (highest busy fraction).

use std::collections::{BTreeMap, HashSet};

use d3former_msg::{StageId, StageTime, LINK_CHANNELS, ROLE_PAIR, ROLE_SOURCE, ROLE_TARGET};
use serde::Serialize;

use super::results::PairTimings;
use super::stats::Summary;

/// `describe_target`, `match`, ...: the stage name plus the cloud's role in the pair.
pub fn label(t: &StageTime) -> String {
    if t.stage == StageId::Link as u32 {
        // `link_fedl`, `link_backbone_target`: the channel that crossed hosts.
        let channel = LINK_CHANNELS.get(t.replica as usize).unwrap_or(&"unknown");
        return match t.role {
            ROLE_TARGET => format!("link_{channel}_target"),
            ROLE_SOURCE => format!("link_{channel}_source"),
            _ => format!("link_{channel}"),
        };
    }
    let name = StageId::from_id(t.stage).map_or("unknown", |s| s.name());
    match t.role {
        ROLE_TARGET => format!("{name}_target"),
        ROLE_SOURCE => format!("{name}_source"),
        _ => name.to_string(),
    }
}

fn is_announcement(t: &StageTime) -> bool {
    t.stage == StageId::Source as u32 && t.role == ROLE_PAIR
}

/// The timings of one pair from its trail; `sink_in_ns`: when the sink took the result.
pub fn pair_timings(trail: &[StageTime], sink_in_ns: u64) -> PairTimings {
    let mut out = PairTimings::default();
    for (i, t) in trail.iter().enumerate() {
        if is_announcement(t) {
            continue;
        }
        let upstream = trail[..i]
            .iter()
            .filter(|u| t.role == ROLE_PAIR || u.role == t.role)
            .map(|u| u.t_out_ns)
            .max();
        let ms = |ns: u64| ns as f64 * 1e-6;
        out.compute_ms
            .insert(label(t), ms(t.t_out_ns.saturating_sub(t.t_in_ns)));
        if let Some(up) = upstream {
            out.queue_ms
                .insert(label(t), ms(t.t_in_ns.saturating_sub(up)));
        }
    }
    if let (Some(first), Some(last)) = (
        trail.iter().map(|t| t.t_in_ns).min(),
        trail.iter().map(|t| t.t_out_ns).max(),
    ) {
        out.queue_ms
            .insert("sink".into(), sink_in_ns.saturating_sub(last) as f64 * 1e-6);
        out.end_to_end_ms = sink_in_ns.saturating_sub(first) as f64 * 1e-6;
    }
    out
}

/// The aggregate profile the sink prints and `bench pipeline` reads.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Profile {
    pub pairs: usize,
    pub wall_s: f64,
    pub pairs_per_s: f64,
    pub compute_ms: BTreeMap<String, Summary>,
    pub queue_ms: BTreeMap<String, Summary>,
    pub end_to_end_ms: Summary,
    /// Fraction of the wall time each stage process was computing (unique work only).
    pub busy: BTreeMap<String, f64>,
    pub bounding_stage: String,
}

/// Builds the profile of `pairs` (trail, sink time, timings) over the run.
pub fn profile(pairs: &[(Vec<StageTime>, u64, PairTimings)]) -> Profile {
    let mut compute: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut queue: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut e2e = Vec::new();
    let mut seen = HashSet::new();
    let mut busy_ns: BTreeMap<String, u64> = BTreeMap::new();
    let (mut t0, mut t1) = (u64::MAX, 0u64);
    for (trail, sink_ns, t) in pairs {
        for (k, v) in &t.compute_ms {
            compute.entry(k.clone()).or_default().push(*v);
        }
        for (k, v) in &t.queue_ms {
            queue.entry(k.clone()).or_default().push(*v);
        }
        e2e.push(t.end_to_end_ms);
        for s in trail {
            t0 = t0.min(s.t_in_ns);
            if seen.insert((s.stage, s.replica, s.t_in_ns)) && !is_announcement(s) {
                let name = StageId::from_id(s.stage).map_or("unknown", |s| s.name());
                let key = if s.stage == StageId::Link as u32 {
                    let channel = LINK_CHANNELS.get(s.replica as usize).unwrap_or(&"unknown");
                    format!("link_{channel}")
                } else {
                    format!("{name}.{}", s.replica)
                };
                *busy_ns.entry(key).or_default() += s.t_out_ns.saturating_sub(s.t_in_ns);
            }
        }
        t1 = t1.max(*sink_ns);
    }
    let wall_ns = t1.saturating_sub(t0).max(1);
    let busy: BTreeMap<String, f64> = busy_ns
        .into_iter()
        .map(|(k, v)| (k, v as f64 / wall_ns as f64))
        .collect();
    let bounding_stage = busy
        .iter()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map(|(k, _)| k.clone())
        .unwrap_or_default();
    let wall_s = wall_ns as f64 * 1e-9;
    Profile {
        pairs: pairs.len(),
        wall_s,
        pairs_per_s: if pairs.is_empty() {
            0.0
        } else {
            pairs.len() as f64 / wall_s
        },
        compute_ms: compute
            .into_iter()
            .map(|(k, v)| (k, Summary::of(&v)))
            .collect(),
        queue_ms: queue
            .into_iter()
            .map(|(k, v)| (k, Summary::of(&v)))
            .collect(),
        end_to_end_ms: Summary::of(&e2e),
        busy,
        bounding_stage,
    }
}

/// The per-stage table.
pub fn format_profile(p: &Profile) -> String {
    let mut s = format!(
        "{} pairs in {:.2} s: {:.2} pairs/s; bounded by {}\n{:<18} {:>30} {:>30}\n",
        p.pairs,
        p.wall_s,
        p.pairs_per_s,
        p.bounding_stage,
        "stage",
        "compute ms p50 / p95 / p99",
        "queue wait ms p50 / p95 / p99"
    );
    let empty = Summary::default();
    let mut keys: Vec<&String> = p.compute_ms.keys().chain(p.queue_ms.keys()).collect();
    keys.sort();
    keys.dedup();
    for k in keys {
        let c = p.compute_ms.get(k).unwrap_or(&empty);
        let q = p.queue_ms.get(k).unwrap_or(&empty);
        s.push_str(&format!(
            "{k:<18} {:>9.2} / {:>8.2} / {:>8.2} {:>10.2} / {:>8.2} / {:>8.2}\n",
            c.p50, c.p95, c.p99, q.p50, q.p95, q.p99
        ));
    }
    let e = &p.end_to_end_ms;
    s.push_str(&format!(
        "{:<18} {:>9.2} / {:>8.2} / {:>8.2}\n",
        "end_to_end", e.p50, e.p95, e.p99
    ));
    let busy: Vec<String> = p
        .busy
        .iter()
        .map(|(k, v)| format!("{k} {:.0}%", v * 100.0))
        .collect();
    s.push_str(&format!("busy: {}\n", busy.join(", ")));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(stage: StageId, role: u16, t_in_ns: u64, t_out_ns: u64) -> StageTime {
        StageTime {
            stage: stage as u32,
            role,
            replica: 0,
            t_in_ns,
            t_out_ns,
        }
    }

    #[test]
    fn queue_wait_follows_the_roles_and_end_to_end_spans_the_trail() {
        let ms = 1_000_000;
        let trail = vec![
            t(StageId::Source, ROLE_PAIR, 0, 0),
            t(StageId::Source, ROLE_TARGET, 0, 2 * ms),
            t(StageId::Describe, ROLE_TARGET, 3 * ms, 10 * ms),
            t(StageId::Source, ROLE_SOURCE, 2 * ms, 4 * ms),
            t(StageId::Describe, ROLE_SOURCE, 10 * ms, 15 * ms),
            t(StageId::Match, ROLE_PAIR, 16 * ms, 20 * ms),
        ];
        let p = pair_timings(&trail, 21 * ms);
        assert_eq!(p.compute_ms["describe_target"], 7.0);
        assert_eq!(p.queue_ms["describe_target"], 1.0);
        assert_eq!(
            p.queue_ms["describe_source"], 6.0,
            "waits on the source cloud, not the target's describe"
        );
        assert_eq!(p.queue_ms["match"], 1.0);
        assert_eq!(p.queue_ms["sink"], 1.0);
        assert_eq!(p.end_to_end_ms, 21.0);
        assert!(!p.compute_ms.contains_key("source"));
        let prof = profile(&[(trail, 21 * ms, p)]);
        assert_eq!(prof.bounding_stage, "describe.0");
        assert!((prof.busy["describe.0"] - 12.0 / 21.0).abs() < 1e-12);
    }
}
