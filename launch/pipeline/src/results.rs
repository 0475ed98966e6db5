//! `results.jsonl`: one JSON object per pair, written by the sink as results arrive.
//!
//! `{"pair", "scene", "target", "source"}` + the [`result_fields`] that `register --json`
//! prints too (`T_target_source` (4 rows), `method`, `estimator`, `correspondences`,
//! `inliers`, `correspondence_inlier_rmse_m`, `fitness`, `inlier_rmse_m`,
//! `fitness_threshold_m`) + `{"timings_ms": {stage: compute ms}, "queue_ms": {stage: wait
//! ms}, "end_to_end_ms"}` or, when the pair failed, `{"pair", "scene", "target", "source",
//! "error"}`. Messages for ids outside the plan (e.g. a malformed
//! message injected on a stage input) become `{"pair", "unplanned": true, "error"}`.

use std::collections::BTreeMap;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};

use d3former_common::Transform;
use d3former_pose::RegistrationResult;
use serde_json::{json, Map, Value};

use d3former_model::Fitness;

use super::spec::Plan;

/// Compute and queue times of one pair, ms, by stage label.
#[derive(Clone, Debug, Default)]
pub struct PairTimings {
    pub compute_ms: BTreeMap<String, f64>,
    pub queue_ms: BTreeMap<String, f64>,
    pub end_to_end_ms: f64,
}

pub fn transform_rows(t: &Transform) -> Value {
    json!((0..4)
        .map(|r| (0..4).map(|c| t[(r, c)]).collect::<Vec<f64>>())
        .collect::<Vec<_>>())
}

fn names(plan: &Plan, pair: u64) -> Option<(Value, Value, Value)> {
    let p = plan.pairs.get(pair as usize)?;
    let name = |c: usize| plan.clouds.get(c).map_or(Value::Null, |c| json!(c.name));
    Some((json!(p.scene), name(p.target), name(p.source)))
}

/// The fields of a registration result that `register --json` and `results.jsonl` share:
/// the estimator's view (`correspondences`, `inliers`: matches within its threshold,
/// `correspondence_inlier_rmse_m`) and Open3D's `RegistrationResult` on the whole clouds
/// (`fitness`, `inlier_rmse_m`, at `fitness_threshold_m`; null when they could not be
/// computed).
pub fn result_fields(
    method: &str,
    estimator: &str,
    r: &RegistrationResult,
    fit: Option<&Fitness>,
) -> Map<String, Value> {
    let mut m = Map::new();
    m.insert("T_target_source".into(), transform_rows(&r.t_target_source));
    m.insert("method".into(), json!(method));
    m.insert("estimator".into(), json!(estimator));
    m.insert("correspondences".into(), json!(r.num_correspondences));
    m.insert("inliers".into(), json!(r.num_inliers));
    m.insert(
        "correspondence_inlier_rmse_m".into(),
        json!(r.inlier_rmse_m),
    );
    m.insert("fitness".into(), json!(fit.map(|f| f.fitness)));
    m.insert("inlier_rmse_m".into(), json!(fit.map(|f| f.inlier_rmse_m)));
    m.insert(
        "fitness_threshold_m".into(),
        json!(fit.map(|f| f.threshold_m)),
    );
    m
}

/// The line for a finished pair; `fit` is `Err(why)` when the clouds could not be re-read.
pub fn ok_line(
    plan: &Plan,
    pair: u64,
    (method, estimator): (&str, &str),
    r: &RegistrationResult,
    fit: Result<&Fitness, &str>,
    t: &PairTimings,
) -> Value {
    let (scene, target, source) =
        names(plan, pair).unwrap_or((Value::Null, Value::Null, Value::Null));
    let mut m = Map::new();
    m.insert("pair".into(), json!(pair));
    m.insert("scene".into(), scene);
    m.insert("target".into(), target);
    m.insert("source".into(), source);
    m.extend(result_fields(method, estimator, r, fit.ok()));
    if let Err(why) = fit {
        m.insert("fitness_error".into(), json!(why));
    }
    m.insert("timings_ms".into(), json!(t.compute_ms));
    m.insert("queue_ms".into(), json!(t.queue_ms));
    m.insert("end_to_end_ms".into(), json!(t.end_to_end_ms));
    let mut v = Value::Object(m);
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
    let Ok(file) = std::fs::File::open(path) else {
        return Vec::new();
    };
    std::io::BufReader::new(file)
        .lines()
        .map_while(Result::ok)
        .filter_map(|line| serde_json::from_str::<Value>(&line).ok())
        .filter(|v| v.get("unplanned").is_none())
        .filter_map(|v| v.get("pair").and_then(Value::as_u64))
        .collect()
}

/// Follows a results file as it grows: each [`ResultsTail::poll`] reads only the bytes
/// appended since the last one (whole lines), so watching a long run costs nothing per
/// existing line. Counts the lines of planned pairs (a pair's first line; the sink writes
/// one per pair).
#[derive(Debug)]
pub struct ResultsTail {
    path: PathBuf,
    offset: u64,
    done: std::collections::HashSet<u64>,
}

impl ResultsTail {
    pub fn new(path: &Path) -> Self {
        let mut tail = Self {
            path: path.to_path_buf(),
            offset: 0,
            done: Default::default(),
        };
        tail.poll();
        tail
    }

    /// Planned pairs with a line so far.
    pub fn poll(&mut self) -> usize {
        use std::io::{Read, Seek, SeekFrom};
        let Ok(mut f) = std::fs::File::open(&self.path) else {
            return self.done.len();
        };
        let len = f.metadata().map(|m| m.len()).unwrap_or(0);
        if len < self.offset {
            // Truncated (a new run with --force): start over.
            (self.offset, self.done) = (0, Default::default());
        }
        let mut buf = Vec::new();
        if f.seek(SeekFrom::Start(self.offset)).is_err() || f.read_to_end(&mut buf).is_err() {
            return self.done.len();
        }
        let whole = buf.iter().rposition(|&c| c == b'\n').map_or(0, |i| i + 1);
        for line in buf[..whole].split(|&c| c == b'\n') {
            if let Ok(v) = serde_json::from_slice::<Value>(line) {
                if v.get("unplanned").is_none() {
                    if let Some(p) = v.get("pair").and_then(Value::as_u64) {
                        self.done.insert(p);
                    }
                }
            }
        }
        self.offset += whole as u64;
        self.done.len()
    }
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
    use crate::spec::{CloudRef, CloudSource, PairRef};

    #[test]
    fn lines_round_trip_the_transform_exactly_and_skip_unplanned_ids() {
        let plan = Plan {
            clouds: vec![
                CloudRef {
                    name: "a".into(),
                    source: CloudSource::File("a.ply".into()),
                    stamp_ns: None,
                },
                CloudRef {
                    name: "b".into(),
                    source: CloudSource::File("b.ply".into()),
                    stamp_ns: None,
                },
            ],
            pairs: vec![PairRef {
                scene: "s".into(),
                target: 0,
                source: 1,
            }],
            stream: false,
            strict: false,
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
        let fit = Fitness {
            fitness: 0.5,
            inlier_rmse_m: 0.02,
            threshold_m: 0.05,
        };
        let line = ok_line(
            &plan,
            0,
            ("fpfh", "ransac"),
            &r,
            Ok(&fit),
            &PairTimings::default(),
        );
        let back: Value = serde_json::from_str(&line.to_string()).unwrap();
        assert_eq!(parse_transform(&back["T_target_source"]).unwrap(), t);
        assert_eq!(back["target"], "a");
        assert_eq!(
            (back["fitness"].as_f64(), back["inlier_rmse_m"].as_f64()),
            (Some(0.5), Some(0.02))
        );
        assert_eq!(back["correspondence_inlier_rmse_m"].as_f64(), Some(0.01));
        let path = std::env::temp_dir().join(format!(
            "d3former-results-test-{}.jsonl",
            std::process::id()
        ));
        let text = format!("{}\n{}\n", line, error_line(&plan, 77, "bad"));
        std::fs::write(&path, text).unwrap();
        assert_eq!(finished_pairs(&path), vec![0]);
        std::fs::remove_file(&path).unwrap();
    }
}

/// A results file could not be written (disk full, quota, I/O error): the run cannot go on,
/// and restarting the writer would not help.
#[derive(Debug, thiserror::Error)]
#[error("write {}: {error}", path.display())]
pub struct ResultsWriteError {
    pub path: PathBuf,
    /// Shown in the message, not as a cause (it would print twice).
    pub error: std::io::Error,
}

/// Appends whole lines to a JSON-lines file: a line that cannot be written completely is
/// cut off again, so the file never ends in half a line.
pub struct LinesWriter {
    file: std::fs::File,
    path: PathBuf,
    len: u64,
}

impl LinesWriter {
    pub fn open(path: &Path) -> Result<Self, ResultsWriteError> {
        let err = |error| ResultsWriteError {
            path: path.to_path_buf(),
            error,
        };
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(err)?;
        let len = file.metadata().map_err(err)?.len();
        Ok(Self {
            file,
            path: path.to_path_buf(),
            len,
        })
    }

    /// Appends `text` (one or more lines, each ending in a newline) or nothing.
    pub fn append(&mut self, text: &str) -> Result<(), ResultsWriteError> {
        let written = self.file.write_all(text.as_bytes());
        if let Err(error) = written {
            // Cut back to the last whole line; if even that fails, the error still names
            // the file and the reader skips an unterminated last line.
            let _ = self.file.set_len(self.len);
            return Err(ResultsWriteError {
                path: self.path.clone(),
                error,
            });
        }
        self.len += text.len() as u64;
        Ok(())
    }

    /// Appends one JSON value as a line.
    pub fn append_value(&mut self, v: &Value) -> Result<(), ResultsWriteError> {
        self.append(&format!("{v}\n"))
    }
}
