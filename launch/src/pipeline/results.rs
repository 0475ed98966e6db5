//! `results.jsonl`: one JSON object per pair, written by the sink as results arrive.
//!
//! `{"pair", "scene", "target", "source", "T_target_source" (4 rows), "inliers",
//! "inlier_rmse_m", "correspondences", "timings_ms": {stage: compute ms}, "queue_ms":
//! {stage: wait ms}, "end_to_end_ms"}` or, when the pair failed, `{"pair", "scene",
//! "target", "source", "error"}`. Messages for ids outside the plan (e.g. a malformed
//! message injected on a stage input) become `{"pair", "unplanned": true, "error"}`.

use std::collections::BTreeMap;
use std::io::BufRead;
use std::path::Path;

use d3former_common::Transform;
use d3former_pose::RegistrationResult;
use serde_json::{json, Value};

use super::spec::Plan;

/// Compute and queue times of one pair, ms, by stage label.
#[derive(Clone, Debug, Default)]
pub struct PairTimings {
    pub compute_ms: BTreeMap<String, f64>,
    pub queue_ms: BTreeMap<String, f64>,
    pub end_to_end_ms: f64,
}

pub fn transform_rows(t: &Transform) -> Value {
    json!((0..4).map(|r| (0..4).map(|c| t[(r, c)]).collect::<Vec<f64>>()).collect::<Vec<_>>())
}

fn names(plan: &Plan, pair: u64) -> Option<(Value, Value, Value)> {
    let p = plan.pairs.get(pair as usize)?;
    let name = |c: usize| plan.clouds.get(c).map_or(Value::Null, |c| json!(c.name));
    Some((json!(p.scene), name(p.target), name(p.source)))
}

/// The line for a finished pair.
pub fn ok_line(plan: &Plan, pair: u64, r: &RegistrationResult, t: &PairTimings) -> Value {
    let (scene, target, source) = names(plan, pair).unwrap_or((Value::Null, Value::Null, Value::Null));
    let mut v = json!({
        "pair": pair,
        "scene": scene,
        "target": target,
        "source": source,
        "T_target_source": transform_rows(&r.t_target_source),
        "inliers": r.num_inliers,
        "inlier_rmse_m": r.inlier_rmse_m,
        "correspondences": r.num_correspondences,
        "timings_ms": t.compute_ms,
        "queue_ms": t.queue_ms,
        "end_to_end_ms": t.end_to_end_ms,
    });
    if names(plan, pair).is_none() {
        v["unplanned"] = json!(true);
    }
    v
}

/// The line for a failed pair (or a bad message for an id outside the plan).
pub fn error_line(plan: &Plan, pair: u64, error: &str) -> Value {
    match names(plan, pair) {
        Some((scene, target, source)) => {
            json!({"pair": pair, "scene": scene, "target": target, "source": source, "error": error})
        }
        None => json!({"pair": pair, "unplanned": true, "error": error}),
    }
}

/// Pair ids of the planned lines already in `path` (missing file: none).
pub fn finished_pairs(path: &Path) -> Vec<u64> {
    let Ok(file) = std::fs::File::open(path) else { return Vec::new() };
    std::io::BufReader::new(file)
        .lines()
        .map_while(Result::ok)
        .filter_map(|line| serde_json::from_str::<Value>(&line).ok())
        .filter(|v| v.get("unplanned").is_none())
        .filter_map(|v| v.get("pair").and_then(Value::as_u64))
        .collect()
}

/// Parses a `T_target_source` value back into a transform.
pub fn parse_transform(v: &Value) -> Option<Transform> {
    let rows = v.as_array()?;
    let mut t = Transform::zeros();
    for (r, row) in rows.iter().enumerate().take(4) {
        for (c, x) in row.as_array()?.iter().enumerate().take(4) {
            t[(r, c)] = x.as_f64()?;
        }
    }
    Some(t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::spec::{CloudRef, CloudSource, PairRef};

    #[test]
    fn lines_round_trip_the_transform_exactly_and_skip_unplanned_ids() {
        let plan = Plan {
            clouds: vec![
                CloudRef { name: "a".into(), source: CloudSource::File("a.ply".into()) },
                CloudRef { name: "b".into(), source: CloudSource::File("b.ply".into()) },
            ],
            pairs: vec![PairRef { scene: "s".into(), target: 0, source: 1 }],
        };
        let mut t = Transform::identity();
        t[(0, 3)] = 0.1 + 0.2; // not representable in short decimal
        t[(1, 0)] = std::f64::consts::PI;
        let r = RegistrationResult {
            t_target_source: t,
            num_inliers: 5,
            inlier_rmse_m: 0.01,
            num_correspondences: 9,
            num_hypotheses: 1,
            num_hypotheses_scored: 1,
            refine_iters: 0,
        };
        let line = ok_line(&plan, 0, &r, &PairTimings::default());
        let back: Value = serde_json::from_str(&line.to_string()).unwrap();
        assert_eq!(parse_transform(&back["T_target_source"]).unwrap(), t);
        assert_eq!(back["target"], "a");
        let path = std::env::temp_dir().join(format!("d3former-results-test-{}.jsonl", std::process::id()));
        let text = format!("{}\n{}\n", line, error_line(&plan, 77, "bad"));
        std::fs::write(&path, text).unwrap();
        assert_eq!(finished_pairs(&path), vec![0]);
        std::fs::remove_file(&path).unwrap();
    }
}
