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

/// The binary with `args`, not started: for a test that sets the environment or the folder.
pub fn command(args: &[&str]) -> Command {
    let mut cmd = Command::new(d3former_bin());
    cmd.args(args);
    cmd
}

/// Runs the binary with `args`, returning its output (never panics on a non-zero exit).
pub fn run(args: &[&str]) -> Output {
    command(args).output().expect("spawn d3former")
}

/// [`run`], checked to exit 0: a failure shows the arguments and stderr.
pub fn run_ok(args: &[&str]) -> Output {
    let out = run(args);
    assert!(out.status.success(), "{args:?} failed: {}", stderr(&out));
    out
}

/// [`run_ok`], its stdout as JSON.
pub fn run_json(args: &[&str]) -> serde_json::Value {
    json(&run_ok(args))
}

/// `out` exited with `code` (a failure shows stderr, where the reason is).
pub fn assert_exit(out: &Output, code: i32) {
    assert_eq!(
        out.status.code(),
        Some(code),
        "expected exit {code}; stdout {} stderr {}",
        stdout(out),
        stderr(out)
    );
}

/// `out`'s stderr contains every one of `needles`.
pub fn assert_stderr_has(out: &Output, needles: &[&str]) {
    assert_contains_all(&stderr(out), needles, "stderr");
}

/// `text` contains every one of `needles` (`what` leads the failure, `text` follows).
pub fn assert_contains_all(text: &str, needles: &[&str], what: &str) {
    for needle in needles {
        assert!(text.contains(needle), "{what}: no {needle:?} in\n{text}");
    }
}

/// Runs `args`, checks that it exits with `code` and that stderr contains every one of
/// `needles` (a failure names the arguments); returns the output.
pub fn run_expect(args: &[&str], code: i32, needles: &[&str]) -> Output {
    let out = run(args);
    let err = stderr(&out);
    assert_eq!(
        out.status.code(),
        Some(code),
        "{args:?}: expected exit {code}, stderr:\n{err}"
    );
    for needle in needles {
        assert!(
            err.contains(needle),
            "{args:?}: no {needle:?} in stderr:\n{err}"
        );
    }
    out
}

/// `register SOURCE TARGET --ransac-iters ITERS --json EXTRA..`, however it exits.
pub fn register_json(source: &Path, target: &Path, iters: &str, extra: &[&str]) -> Output {
    let mut args = vec![
        "register",
        source.to_str().unwrap(),
        target.to_str().unwrap(),
        "--ransac-iters",
        iters,
        "--json",
    ];
    args.extend_from_slice(extra);
    run(&args)
}

/// The files of [`REAL_PAIR`] as arguments: source, target and ground truth.
pub fn real_pair_args() -> [String; 3] {
    let pair = real(REAL_PAIR);
    [
        "source_cloud_bin_6.npy",
        "target_cloud_bin_0.npy",
        "T_target_source.txt",
    ]
    .map(|f| pair.join(f).display().to_string())
}

/// The files of the real LiDAR pair (`lidar-urban-pair`) as arguments: source, target and
/// ground truth.
pub fn lidar_pair_args() -> [String; 3] {
    let pair = real("lidar-urban-pair");
    ["source.pcd", "target.pcd", "T_target_source.txt"].map(|f| pair.join(f).display().to_string())
}

/// `launch --input INPUT --output OUTPUT EXTRA..`, the arguments every launch test starts from.
pub fn launch_args<'a>(input: &'a Path, output: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "launch",
        "--input",
        input.to_str().unwrap(),
        "--output",
        output.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    args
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

/// `synth indoor --out OUT --scenes SCENES --fragments-per-scene FRAGMENTS --seed SEED`,
/// checked to exit 0.
pub fn synth_indoor(out: &Path, scenes: &str, fragments: &str, seed: &str) {
    let o = out.to_str().unwrap();
    run_ok(&[
        "synth",
        "indoor",
        "--out",
        o,
        "--scenes",
        scenes,
        "--fragments-per-scene",
        fragments,
        "--seed",
        seed,
    ]);
}

/// A generated 3DMatch-layout set (2 scenes x 4 fragments); returns the benchmark root.
pub fn synth_set(dir: &Path) -> PathBuf {
    let out = dir.join("synth");
    synth_indoor(&out, "2", "4", "3");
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

/// `weights init --preset PRESET --seed SEED --out FILE`, checked to exit 0.
pub fn weights_init(file: &Path, preset: &str, seed: &str) {
    run_ok(&[
        "weights",
        "init",
        "--preset",
        preset,
        "--seed",
        seed,
        "--out",
        file.to_str().unwrap(),
    ]);
}

/// Random indoor-small weights (seed 1: the same bits every time) in `dir`.
pub fn random_weights(dir: &Path) -> PathBuf {
    let w = dir.join("rand.safetensors");
    weights_init(&w, "indoor-small", "1");
    w
}

/// `register --method learned --model W --preset indoor-small --estimator lgr --json` on
/// [`REAL_PAIR`]: `W` holds [`random_weights`] (indoor-small's), and the pipelines compared
/// with it name that preset (the indoor default, `indoor-small-cyl`, has the same tensors
/// but another kernel frame, so it would load them and compute something else).
pub fn register_learned_real(w: &Path) -> Output {
    let [source, target, _] = real_pair_args();
    let model = w.to_str().unwrap();
    run(&[
        "register",
        &source,
        &target,
        "--method",
        "learned",
        "--model",
        model,
        "--preset",
        "indoor-small",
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

/// `eval --benchmark 3dmatch --root ROOT --method METHOD [extra..] --json -`.
pub fn eval_args<'a>(root: &'a Path, method: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "eval",
        "--benchmark",
        "3dmatch",
        "--root",
        root.to_str().unwrap(),
        "--method",
        method,
    ];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--json", "-"]);
    args
}

/// [`eval_args`] run and checked to exit 0 (stderr has the table).
pub fn eval_out(root: &Path, method: &str, extra: &[&str]) -> Output {
    run_ok(&eval_args(root, method, extra))
}

/// [`eval_out`]'s JSON summary.
pub fn eval_json(root: &Path, method: &str, extra: &[&str]) -> serde_json::Value {
    json(&eval_out(root, method, extra))
}
