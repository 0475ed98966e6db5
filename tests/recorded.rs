//! `register`, `eval` and `launch` give the same bits on the real pairs, for both methods,
//! as the values recorded in `tests/recorded/` (recorded at commit ede4231, before the
//! `launch` crate was split into cli / model / pipeline / train).
//!
//! Each case runs the binary, keeps its JSON output less what varies from run to run
//! (timings, temporary paths, process ids) and compares it, number for number, with the
//! recorded file: `serde_json` prints the shortest text that reads back as the same `f64`,
//! so equal text is equal bits. A change that is meant to move a number records the new
//! value with `D3FORMER_RECORD=1 cargo test --release --test recorded` and says so in its
//! commit; CI refuses to record.

mod support;

use std::path::{Path, PathBuf};

use serde_json::Value;
use support::{assemble_real_benchmark, eval_json, real, run, stderr, REAL_PAIR};

/// Keys whose values depend on the run, not on the input: wall-clock times, paths of
/// temporary folders, process ids.
fn varies(key: &str) -> bool {
    key.ends_with("_ms")
        || key.ends_with("_ns")
        || key.ends_with("_s")
        || matches!(
            key,
            "timings_ms" | "times" | "timing" | "stages" | "path" | "root" | "pid" | "date"
        )
}

/// The value without its run-dependent keys.
fn stable(v: &Value) -> Value {
    match v {
        Value::Object(m) => Value::Object(
            m.iter()
                .filter(|(k, _)| !varies(k))
                .map(|(k, v)| (k.clone(), stable(v)))
                .collect(),
        ),
        Value::Array(a) => Value::Array(a.iter().map(stable).collect()),
        other => other.clone(),
    }
}

fn recorded_path(case: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join("recorded")
        .join(format!("{case}.json"))
}

/// Compares `got` with the recorded value of `case` (or records it, see the module docs).
fn check(case: &str, got: &Value) {
    let got = serde_json::to_string_pretty(&stable(got)).unwrap() + "\n";
    let path = recorded_path(case);
    if std::env::var_os("D3FORMER_RECORD").is_some() {
        assert!(
            std::env::var_os("CI").is_none(),
            "D3FORMER_RECORD is refused under CI"
        );
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, &got).unwrap();
        return;
    }
    let want = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (record it first)", path.display()));
    assert!(
        got == want,
        "{case}: the output differs from {}\n--- recorded\n{want}\n--- now\n{got}",
        path.display()
    );
}

fn json_of(args: &[&str]) -> Value {
    let out = run(args);
    assert!(out.status.success(), "{args:?}: {}", stderr(&out));
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{args:?}: stdout is not JSON ({e})"))
}

fn pair_files(pair: &str) -> (String, String) {
    let dir = real(pair);
    let find = |prefix: &str| {
        std::fs::read_dir(&dir)
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .find(|p| {
                let name = p.file_name().unwrap().to_string_lossy();
                name.starts_with(prefix) && !name.starts_with("T_")
            })
            .unwrap_or_else(|| panic!("no {prefix}* in {}", dir.display()))
            .to_string_lossy()
            .into_owned()
    };
    (find("source"), find("target"))
}

#[test]
fn register_gives_the_recorded_poses_on_the_real_pairs() {
    for (pair, name) in [(REAL_PAIR, "3dmatch"), ("lidar-urban-pair", "lidar")] {
        let (source, target) = pair_files(pair);
        for method in ["fpfh", "learned"] {
            let v = json_of(&["register", &source, &target, "--method", method, "--json"]);
            check(&format!("register-{method}-{name}"), &v);
        }
    }
}

#[test]
fn eval_gives_the_recorded_summary_on_the_real_benchmark_pair() {
    let dir = tempfile::tempdir().unwrap();
    assemble_real_benchmark(dir.path());
    for method in ["fpfh", "learned"] {
        let v = eval_json(dir.path(), method, &[]);
        check(&format!("eval-{method}-3dmatch"), &v);
    }
}

#[test]
fn launch_gives_the_recorded_results_on_the_real_pair() {
    for method in ["fpfh", "learned"] {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        let input = real(REAL_PAIR);
        let r = run(&[
            "launch",
            "--input",
            input.to_str().unwrap(),
            "--output",
            out.to_str().unwrap(),
            "--method",
            method,
        ]);
        assert!(r.status.success(), "launch {method}: {}", stderr(&r));
        let text = std::fs::read_to_string(out.join("results.jsonl")).unwrap();
        let lines: Vec<Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        check(&format!("launch-{method}-3dmatch"), &Value::Array(lines));
    }
}
