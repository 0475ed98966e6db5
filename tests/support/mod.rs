//! Helpers shared by the end-to-end tests: where the built binary and the real data are.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// `target/<profile>/d3former`, next to this test executable's `deps/` folder.
///
/// The root package's tests cannot ask cargo for another package's binary, so the
/// README's test command builds it first (`cargo build --release --workspace --bins`).
pub fn d3former_bin() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>");
    let bin = profile_dir.join("d3former");
    assert!(
        bin.exists(),
        "{} is missing: run `cargo build --release --workspace --bins` before the tests",
        bin.display()
    );
    bin
}

/// `../shared/data` beside the workspace.
pub fn shared_data() -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let data = root.join("..").join("shared").join("data");
    assert!(
        data.is_dir(),
        "{} is missing: the tests read real scans from there",
        data.display()
    );
    data
}

pub fn real(rel: &str) -> PathBuf {
    shared_data().join("real").join(rel)
}

/// Runs the binary with `args`, returning its output (never panics on a non-zero exit).
pub fn run(args: &[&str]) -> Output {
    Command::new(d3former_bin())
        .args(args)
        .output()
        .expect("spawn d3former")
}

pub fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

pub fn json(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "stdout is not JSON ({e}):\n{}\nstderr:\n{}",
            stdout(out),
            stderr(out)
        )
    })
}

/// A generated 3DMatch-layout set (2 scenes x 4 fragments); returns the benchmark root.
pub fn synth_set(dir: &Path) -> PathBuf {
    let out = dir.join("synth");
    let o = out.to_str().unwrap();
    let r = run(&[
        "synth",
        "indoor",
        "--out",
        o,
        "--scenes",
        "2",
        "--fragments-per-scene",
        "4",
        "--seed",
        "3",
    ]);
    assert!(r.status.success(), "synth failed: {}", stderr(&r));
    out.join("3dmatch")
}

/// Pairs of a generated set (gt.log has 5 lines per pair).
pub fn synth_pair_count(root: &Path) -> usize {
    std::fs::read_dir(root)
        .unwrap()
        .flatten()
        .map(|scene| {
            std::fs::read_to_string(scene.path().join("gt.log"))
                .unwrap_or_default()
                .lines()
                .count()
                / 5
        })
        .sum()
}

/// The real 3DMatch pair the end-to-end tests register.
pub const REAL_PAIR: &str = "3dmatch-redkitchen-0-6";

/// Random indoor-small weights (seed 1: the same bits every time) in `dir`.
pub fn random_weights(dir: &Path) -> PathBuf {
    let w = dir.join("rand.safetensors");
    let init = run(&[
        "weights",
        "init",
        "--preset",
        "indoor-small",
        "--seed",
        "1",
        "--out",
        w.to_str().unwrap(),
    ]);
    assert!(init.status.success(), "weights init: {}", stderr(&init));
    w
}

/// `register --method learned --model W --estimator lgr --json` on [`REAL_PAIR`].
pub fn register_learned_real(w: &Path) -> Output {
    let pair = real(REAL_PAIR);
    let (source, target) = (
        pair.join("source_cloud_bin_6.npy"),
        pair.join("target_cloud_bin_0.npy"),
    );
    run(&[
        "register",
        source.to_str().unwrap(),
        target.to_str().unwrap(),
        "--method",
        "learned",
        "--model",
        w.to_str().unwrap(),
        "--estimator",
        "lgr",
        "--json",
    ])
}

/// The raw text of the `"T_target_source"` array in one JSON line (the numbers as printed).
pub fn t_text(line: &str) -> String {
    let key = "\"T_target_source\":";
    let start = line
        .find(key)
        .unwrap_or_else(|| panic!("no T_target_source in {line}"))
        + key.len();
    let end = line[start..]
        .find("]]")
        .unwrap_or_else(|| panic!("unterminated T_target_source in {line}"));
    line[start..start + end + 2].to_string()
}

pub fn lines(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .map(str::to_string)
        .collect()
}

pub fn parse(line: &str) -> serde_json::Value {
    serde_json::from_str(line).unwrap_or_else(|e| panic!("not JSON ({e}): {line}"))
}

/// Planned lines by pair id; panics when a pair has more than one.
pub fn planned_by_pair(lines: &[String]) -> std::collections::BTreeMap<u64, String> {
    let mut out = std::collections::BTreeMap::new();
    for line in lines {
        let v = parse(line);
        if v.get("unplanned").is_some() {
            continue;
        }
        let pair = v["pair"]
            .as_u64()
            .unwrap_or_else(|| panic!("line without pair id: {line}"));
        assert!(
            out.insert(pair, line.clone()).is_none(),
            "pair {pair} has two lines:\n{}",
            lines.join("\n")
        );
    }
    out
}

/// Copies the `i j n` block (header + `rows` lines) of a gt file.
fn block(path: &Path, header: &str, rows: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let at = lines
        .iter()
        .position(|l| {
            l.split_whitespace().take(2).collect::<Vec<_>>()
                == header.split(' ').collect::<Vec<_>>()
        })
        .unwrap_or_else(|| panic!("no block {header} in {}", path.display()));
    lines[at..=at + rows].join("\n") + "\n"
}

/// A 3DMatch-layout benchmark of the real pair in `root` (the official layout: fragments in
/// `<scene>/`, gt files in `<scene>-evaluation/`, the pair's gt.log / gt.info blocks).
pub fn assemble_real_benchmark(root: &Path) {
    let scene = root.join("7-scenes-redkitchen");
    let eval = root.join("7-scenes-redkitchen-evaluation");
    std::fs::create_dir_all(&scene).unwrap();
    std::fs::create_dir_all(&eval).unwrap();
    let pair = real("3dmatch-redkitchen-0-6");
    std::os::unix::fs::symlink(
        pair.join("target_cloud_bin_0.npy"),
        scene.join("cloud_bin_0.npy"),
    )
    .unwrap();
    std::os::unix::fs::symlink(
        pair.join("source_cloud_bin_6.npy"),
        scene.join("cloud_bin_6.npy"),
    )
    .unwrap();
    let bench = real("3dmatch-benchmark-redkitchen");
    std::fs::write(eval.join("gt.log"), block(&bench.join("gt.log"), "0 6", 4)).unwrap();
    std::fs::write(
        eval.join("gt.info"),
        block(&bench.join("gt.info"), "0 6", 6),
    )
    .unwrap();
}

/// `eval --benchmark 3dmatch --root ROOT --method METHOD [extra..] --json -`, checked to exit 0,
/// its JSON summary.
pub fn eval_json(root: &Path, method: &str, extra: &[&str]) -> serde_json::Value {
    let root = root.to_str().unwrap();
    let mut args = vec![
        "eval",
        "--benchmark",
        "3dmatch",
        "--root",
        root,
        "--method",
        method,
    ];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--json", "-"]);
    let out = run(&args);
    assert!(out.status.success(), "{args:?}: {}", stderr(&out));
    json(&out)
}
