//! The multi-process pipeline end to end: `d3former launch` starts the real stage processes
//! (source, describe, match, pose, sink) over iceoryx2 shared memory.
//!
//! - its `T_target_source` equals `d3former register` in-process bit for bit (real pair and a
//!   generated 3DMatch-layout set; compared as the printed JSON numbers, which are the
//!   shortest round-trip form of each f64), for the learned path (backbone, fedl, rkdl
//!   processes, random weights) too;
//! - SIGKILL of stages mid-stream: restarted, still exactly one line per pair, same numbers;
//! - a malformed message on a stage's input becomes an error record, the run goes on;
//! - Ctrl-C (SIGINT) leaves no process and no iceoryx2 file behind.

mod support;

use std::collections::BTreeMap;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use support::{d3former_bin, real, run, stderr, stdout};

const PAIR: &str = "3dmatch-redkitchen-0-6";
/// Few RANSAC iterations keep every run short; the comparison is exact either way.
const ITERS: &str = "2000";
const TIMEOUT: Duration = Duration::from_secs(90);

/// The raw text of the `"T_target_source"` array in one JSON line (the numbers as printed).
fn t_text(line: &str) -> String {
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

fn lines(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .map(str::to_string)
        .collect()
}

fn parse(line: &str) -> Value {
    serde_json::from_str(line).unwrap_or_else(|e| panic!("not JSON ({e}): {line}"))
}

/// Planned lines by pair id; panics when a pair has more than one.
fn planned_by_pair(lines: &[String]) -> BTreeMap<u64, String> {
    let mut out = BTreeMap::new();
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

/// A generated 3DMatch-layout set (2 scenes x 4 fragments); returns the benchmark root.
fn synth_set(dir: &Path) -> PathBuf {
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

/// `d3former launch` started in the background, in its own process group, its stderr in a file.
struct Launch {
    child: Child,
    out: PathBuf,
    log: PathBuf,
}

impl Launch {
    fn start(input: &Path, out: &Path, extra: &[&str]) -> Launch {
        let log = out.with_extension("log");
        let err = std::fs::File::create(&log).unwrap();
        let child = Command::new(d3former_bin())
            .args([
                "launch",
                "--input",
                input.to_str().unwrap(),
                "--output",
                out.to_str().unwrap(),
                "--ransac-iters",
                ITERS,
            ])
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(err)
            .process_group(0)
            .spawn()
            .expect("spawn d3former launch");
        Launch {
            child,
            out: out.to_path_buf(),
            log,
        }
    }

    fn results(&self) -> PathBuf {
        self.out.join("results.jsonl")
    }

    fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// The launcher's process list once every stage (the source last) is up.
    fn pids(&self) -> Value {
        let path = self.out.join("results.pids.json");
        wait_until(&format!("{} lists every stage", path.display()), || {
            let v: Value = serde_json::from_str(&std::fs::read_to_string(&path).ok()?).ok()?;
            let stages = v["stages"].as_array()?;
            stages
                .iter()
                .any(|s| s["stage"] == "source")
                .then_some(v.clone())
        })
    }

    fn stage_pid(&self, stage: &str) -> u32 {
        stage_pid(&self.pids(), stage)
    }

    /// Waits until results.jsonl has at least `n` lines; returns how many it has.
    fn wait_lines(&mut self, n: usize) -> usize {
        let path = self.results();
        let got = wait_until(&format!("{n} result lines"), || {
            if let Ok(Some(status)) = self.child.try_wait() {
                panic!(
                    "launcher exited ({status}) before {n} lines:\n{}",
                    std::fs::read_to_string(&path).unwrap_or_default()
                );
            }
            let k = lines(&path).len();
            (k >= n).then_some(k)
        });
        got
    }

    fn wait(mut self) -> (ExitStatus, String) {
        let deadline = Instant::now() + TIMEOUT;
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return (status, self.log());
            }
            if Instant::now() > deadline {
                let _ = Command::new("kill")
                    .args(["-KILL", "--", &format!("-{}", self.child.id())])
                    .status();
                panic!("launcher still running after {TIMEOUT:?}:\n{}", self.log());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

fn stage_pid(pids: &Value, stage: &str) -> u32 {
    pids["stages"]
        .as_array()
        .and_then(|s| s.iter().find(|s| s["stage"] == stage))
        .and_then(|s| s["pid"].as_u64())
        .unwrap_or_else(|| panic!("no {stage} in {pids}")) as u32
}

fn wait_until<T>(what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + TIMEOUT;
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn signal(pid: &str, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, "--", pid])
        .status()
        .expect("run kill")
        .success();
    assert!(ok, "kill {sig} {pid} failed");
}

/// Running (a zombie has exited: it holds no memory and no files).
fn alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => false,
        Ok(stat) => stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_some_and(|s| s != "Z"),
    }
}

/// The result fields `register --json` and `results.jsonl` share (README), by name.
const SHARED_FIELDS: [&str; 8] = [
    "method",
    "estimator",
    "correspondences",
    "inliers",
    "correspondence_inlier_rmse_m",
    "fitness",
    "inlier_rmse_m",
    "fitness_threshold_m",
];

/// `register --json` for one pair: `Ok(T text, its JSON)` or `Err(stderr)` when it exits 1.
fn register(source: &Path, target: &Path) -> Result<(String, Value), String> {
    let out = run(&[
        "register",
        source.to_str().unwrap(),
        target.to_str().unwrap(),
        "--ransac-iters",
        ITERS,
        "--json",
    ]);
    match out.status.code() {
        Some(0) => {
            let text = stdout(&out);
            Ok((t_text(&text), parse(text.trim())))
        }
        Some(1) => Err(stderr(&out)),
        other => panic!(
            "register {}: exit {other:?}: {}",
            source.display(),
            stderr(&out)
        ),
    }
}

/// Every planned line of `results` against `register` on the same files.
fn assert_equals_register(
    results: &BTreeMap<u64, String>,
    path_of: impl Fn(&Value, &str) -> PathBuf,
) {
    for (pair, line) in results {
        let v = parse(line);
        let (target, source) = (path_of(&v, "target"), path_of(&v, "source"));
        match (
            register(&source, &target),
            v.get("error").and_then(Value::as_str),
        ) {
            (Ok((t, reg)), None) => {
                assert_eq!(t_text(line), t, "pair {pair}: pipeline and register differ");
                for key in SHARED_FIELDS {
                    assert!(
                        !reg[key].is_null(),
                        "pair {pair}: register has no {key}: {reg}"
                    );
                    assert_eq!(
                        v[key], reg[key],
                        "pair {pair}: {key} differs from register's"
                    );
                }
            }
            (Err(reg_err), Some(err)) => {
                assert!(
                    reg_err.contains(err),
                    "pair {pair}: pipeline error {err:?}, register said {reg_err}"
                );
            }
            (Ok(_), Some(err)) => {
                panic!("pair {pair}: pipeline failed ({err}) but register succeeded")
            }
            (Err(e), None) => panic!("pair {pair}: pipeline succeeded but register failed: {e}"),
        }
    }
}

#[test]
fn pipeline_equals_register_bit_for_bit_on_the_real_pair() {
    let dir = tempfile::tempdir().unwrap();
    let launch = Launch::start(&real(PAIR), &dir.path().join("out"), &[]);
    let results = launch.results();
    let (status, log) = launch.wait();
    assert!(status.success(), "launch failed:\n{log}");
    let by_pair = planned_by_pair(&lines(&results));
    assert_eq!(by_pair.len(), 1, "one pair, one line");
    let v = parse(&by_pair[&0]);
    assert_eq!(
        (v["target"].as_str(), v["source"].as_str()),
        (Some("target_cloud_bin_0"), Some("source_cloud_bin_6"))
    );
    assert!(v.get("error").is_none(), "the real pair failed: {v}");
    assert_equals_register(&by_pair, |v, role| {
        real(PAIR).join(format!("{}.npy", v[role].as_str().unwrap()))
    });
}

#[test]
fn pipeline_equals_register_bit_for_bit_on_a_synthetic_set() {
    let dir = tempfile::tempdir().unwrap();
    let root = synth_set(dir.path());
    let launch = Launch::start(&root, &dir.path().join("out"), &[]);
    let results = launch.results();
    let (status, log) = launch.wait();
    assert!(status.success(), "launch failed:\n{log}");
    let by_pair = planned_by_pair(&lines(&results));
    let expected = synth_pair_count(&root);
    assert_eq!(
        by_pair.keys().copied().collect::<Vec<_>>(),
        (0..expected as u64).collect::<Vec<_>>()
    );
    let ok = by_pair
        .values()
        .filter(|l| parse(l).get("error").is_none())
        .count();
    assert!(ok >= 2, "most pairs should register: {ok} of {expected}");
    assert_equals_register(&by_pair, |v, role| {
        root.join(v["scene"].as_str().unwrap())
            .join(format!("{}.ply", v[role].as_str().unwrap()))
    });

    // Replicated describe and match stages (single-threaded processes) give the same lines.
    let toml = dir.path().join("replicas.toml");
    std::fs::write(
        &toml,
        "[stages.describe]\nreplicas = 2\nthreads = 1\n[stages.match]\nreplicas = 2\nthreads = 1\n",
    )
    .unwrap();
    let launch = Launch::start(
        &root,
        &dir.path().join("replicas"),
        &[toml.to_str().unwrap()],
    );
    let pids = launch.pids();
    let count = |stage: &str| {
        pids["stages"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|s| s["stage"] == stage)
            .count()
    };
    assert_eq!((count("describe"), count("match")), (2, 2), "{pids}");
    let results = launch.results();
    let (status, log) = launch.wait();
    assert!(status.success(), "launch with replicas failed:\n{log}");
    let replicated = planned_by_pair(&lines(&results));
    assert_eq!(replicated.len(), by_pair.len());
    for (pair, line) in &by_pair {
        let (a, b) = (parse(line), parse(&replicated[pair]));
        match a.get("error") {
            Some(err) => assert_eq!(b.get("error"), Some(err), "pair {pair}"),
            None => assert_eq!(
                t_text(&replicated[pair]),
                t_text(line),
                "pair {pair}: replicas changed the result"
            ),
        }
    }
}

/// The learned path as processes (source -> backbone -> fedl -> rkdl -> pose -> sink, the
/// backbone feeding both fedl and rkdl) equals `register --method learned` bit for bit on the
/// real pair, with random indoor-small weights; once from the command line, once from a
/// pipeline TOML naming the method, model and preset.
#[test]
fn learned_pipeline_equals_register_bit_for_bit_on_the_real_pair() {
    let dir = tempfile::tempdir().unwrap();
    let weights = dir.path().join("rand.safetensors");
    let w = weights.to_str().unwrap();
    let init = run(&[
        "weights",
        "init",
        "--preset",
        "indoor-small",
        "--seed",
        "1",
        "--out",
        w,
    ]);
    assert!(
        init.status.success(),
        "weights init failed: {}",
        stderr(&init)
    );
    let (source, target) = (
        real(PAIR).join("source_cloud_bin_6.npy"),
        real(PAIR).join("target_cloud_bin_0.npy"),
    );
    let reg = run(&[
        "register",
        source.to_str().unwrap(),
        target.to_str().unwrap(),
        "--method",
        "learned",
        "--model",
        w,
        "--estimator",
        "lgr",
        "--json",
    ]);
    assert!(
        reg.status.success(),
        "register --method learned failed: {}",
        stderr(&reg)
    );
    let reg_text = stdout(&reg);
    let reg_v = parse(reg_text.trim());

    let toml = dir.path().join("learned.toml");
    std::fs::write(
        &toml,
        format!(
            "method = \"learned\"\nmodel = {w:?}\npreset = \"indoor-small\"\nestimator = \"lgr\"\n"
        ),
    )
    .unwrap();
    let cli = ["--method", "learned", "--model", w, "--estimator", "lgr"];
    for (name, extra) in [("cli", &cli[..]), ("toml", &[toml.to_str().unwrap()][..])] {
        let launch = Launch::start(&real(PAIR), &dir.path().join(name), extra);
        let pids = launch.pids();
        let mut stages: Vec<&str> = pids["stages"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["stage"].as_str().unwrap())
            .collect();
        stages.sort_unstable();
        assert_eq!(
            stages,
            ["backbone", "fedl", "pose", "rkdl", "sink", "source"],
            "{name}: {pids}"
        );
        let results = launch.results();
        let (status, log) = launch.wait();
        assert!(status.success(), "{name}: launch failed:\n{log}");
        let by_pair = planned_by_pair(&lines(&results));
        assert_eq!(by_pair.len(), 1, "{name}: one pair, one line");
        let v = parse(&by_pair[&0]);
        assert!(
            v.get("error").is_none(),
            "{name}: the learned pipeline failed: {v}"
        );
        assert_eq!(
            t_text(&by_pair[&0]),
            t_text(&reg_text),
            "{name}: pipeline and register --method learned differ"
        );
        for key in SHARED_FIELDS {
            assert_eq!(v[key], reg_v[key], "{name}: {key} differs from register's");
        }
        for stage in ["backbone_source", "backbone_target", "fedl", "rkdl", "pose"] {
            assert!(
                v["timings_ms"][stage].as_f64().is_some(),
                "{name}: no {stage} timing in {v}"
            );
        }
    }
}

/// Pairs in the gt.log files of a 3DMatch-layout root (3 lines of header + 4 of matrix each).
fn synth_pair_count(root: &Path) -> usize {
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

#[test]
fn sigkill_of_stages_mid_stream_still_gives_one_result_per_pair() {
    let dir = tempfile::tempdir().unwrap();
    let root = synth_set(dir.path());
    let reference = Launch::start(&root, &dir.path().join("ref"), &[]);
    let ref_results = reference.results();
    let (status, log) = reference.wait();
    assert!(status.success(), "reference run failed:\n{log}");
    let want = planned_by_pair(&lines(&ref_results));
    let n = want.len();
    assert!(n >= 4, "the stream should have a few pairs, got {n}");

    // One pair in flight: a cloud the killed match stage had cached for a later pair is
    // not part of the re-sent window, so the source must send it again by itself.
    let toml = dir.path().join("window1.toml");
    std::fs::write(&toml, "window = 1\n").unwrap();
    let mut launch = Launch::start(&root, &dir.path().join("out"), &[toml.to_str().unwrap()]);
    let mut killed = Vec::new();
    for (stage, after) in [("describe", 1), ("match", 1)] {
        let got = launch.wait_lines(after);
        assert!(
            got < n,
            "{stage}: the stream ended before the kill ({got} of {n} lines)"
        );
        let pid = launch.stage_pid(stage);
        signal(&pid.to_string(), "-KILL");
        killed.push((stage, pid));
        // Wait until the supervisor has restarted it (a new pid in the pids file).
        wait_until(&format!("{stage} restarted"), || {
            (launch.stage_pid(stage) != pid).then_some(())
        });
    }
    let results = launch.results();
    let (status, log) = launch.wait();
    assert!(status.success(), "launch failed after the kills:\n{log}");
    assert!(
        !log.contains("re-sending unfinished pairs"),
        "recovery needed the watchdog:\n{log}"
    );
    for (stage, _) in &killed {
        assert!(
            log.contains(&format!("stage {stage} #0 exited (signal: 9")),
            "no restart of {stage} logged:\n{log}"
        );
    }
    let got = planned_by_pair(&lines(&results));
    assert_eq!(
        got.len(),
        n,
        "one line per pair:\n{}",
        lines(&results).join("\n")
    );
    for (pair, line) in &want {
        let other = &got[pair];
        match parse(line).get("error") {
            Some(err) => assert_eq!(parse(other).get("error"), Some(err), "pair {pair}"),
            None => assert_eq!(
                t_text(other),
                t_text(line),
                "pair {pair} differs after the restarts"
            ),
        }
    }
}

#[test]
fn a_malformed_message_on_a_stage_input_becomes_an_error_record_and_the_run_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let root = synth_set(dir.path());
    let n = synth_pair_count(&root);
    let launch = Launch::start(&root, &dir.path().join("out"), &[]);
    let pids = launch.pids();
    let run_spec = pids["run_spec"].as_str().unwrap().to_string();
    // Each injector keeps its publisher until the run ends (iceoryx2 drops the unread
    // samples of a publisher that is gone).
    let inject = |channel: &str, defect: &str, pair: &str| {
        Command::new(d3former_bin())
            .args([
                "debug",
                "inject",
                "--run",
                &run_spec,
                "--channel",
                channel,
                "--defect",
                defect,
                "--pair",
                pair,
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn d3former debug inject")
    };
    // The pose stage's input: a tensor of the wrong shape. The match stage's input: a header
    // whose tensor table points past the payload.
    let injectors = [
        inject("corr", "shape", "1000000"),
        inject("pairs", "bounds", "1000001"),
    ];
    let results = launch.results();
    let (status, log) = launch.wait();
    for child in injectors {
        let out = child.wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "inject failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    assert!(
        status.success(),
        "the pipeline did not survive the bad messages:\n{log}"
    );
    let all = lines(&results);
    let find = |pair: u64| {
        all.iter()
            .position(|l| parse(l)["pair"].as_u64() == Some(pair))
            .unwrap_or_else(|| panic!("no record for injected pair {pair}:\n{}", all.join("\n")))
    };
    let (shape_at, bounds_at) = (find(1_000_000), find(1_000_001));
    let shape = parse(&all[shape_at]);
    assert_eq!(shape["unplanned"], true);
    let err = shape["error"].as_str().unwrap();
    assert!(err.contains("corr") && err.contains("[7, 2]"), "{err}");
    let err = parse(&all[bounds_at])["error"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(
        err.contains("pairs") && err.contains("beyond payload"),
        "{err}"
    );
    let by_pair = planned_by_pair(&all);
    assert_eq!(
        by_pair.len(),
        n,
        "every planned pair still has its line:\n{}",
        all.join("\n")
    );
    let last_planned = all
        .iter()
        .rposition(|l| parse(l).get("unplanned").is_none())
        .unwrap();
    assert!(
        shape_at < last_planned,
        "the run went on after the bad message:\n{}",
        all.join("\n")
    );
}

/// SIGINT to `target` (the launcher's pid, or `-pgid` for the whole group as a terminal's
/// Ctrl-C does) mid-stream; then nothing of the run may be left.
fn interrupt_leaves_nothing(to_group: bool) {
    let dir = tempfile::tempdir().unwrap();
    let root = synth_set(dir.path());
    let mut launch = Launch::start(&root, &dir.path().join("out"), &[]);
    let pids = launch.pids();
    let id = pids["pipeline"].as_str().unwrap().to_string();
    let run_dir = PathBuf::from(pids["run_spec"].as_str().unwrap())
        .parent()
        .unwrap()
        .to_path_buf();
    let mut procs: Vec<u32> = pids["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["pid"].as_u64().unwrap() as u32)
        .collect();
    let launcher = launch.child.id();
    procs.push(launcher);
    let n = synth_pair_count(&root);
    let got = launch.wait_lines(1);
    assert!(got < n, "the stream ended before the interrupt");
    let shm_prefix = format!("d3f_{id}_");
    let shm = || -> Vec<String> {
        std::fs::read_dir("/dev/shm")
            .map(|d| {
                d.flatten()
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|n| n.starts_with(&shm_prefix))
                    .collect()
            })
            .unwrap_or_default()
    };
    let iox_root = std::env::temp_dir().join("d3former-iox2").join(&id);
    assert!(
        !shm().is_empty() && iox_root.exists(),
        "the running pipeline should have iceoryx2 files"
    );
    signal(
        &if to_group {
            format!("-{launcher}")
        } else {
            launcher.to_string()
        },
        "-INT",
    );
    let (status, log) = launch.wait();
    assert!(
        !status.success(),
        "an interrupted run is not a success:\n{log}"
    );
    assert!(log.contains("interrupted"), "{log}");
    // Stages the launcher reaped are gone at once; give the rest a moment.
    let deadline = Instant::now() + Duration::from_secs(5);
    while procs.iter().any(|&p| alive(p)) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    let left: Vec<u32> = procs.iter().copied().filter(|&p| alive(p)).collect();
    assert!(left.is_empty(), "processes left: {left:?}\n{log}");
    assert_eq!(
        shm(),
        Vec::<String>::new(),
        "shared-memory files left in /dev/shm"
    );
    assert!(!iox_root.exists(), "{} left", iox_root.display());
    assert!(!run_dir.exists(), "{} left", run_dir.display());
    assert!(
        !dir.path().join("out/results.pids.json").exists(),
        "pids file left"
    );
}

#[test]
fn sigint_to_the_launcher_leaves_no_process_and_no_shared_memory() {
    interrupt_leaves_nothing(false);
}

#[test]
fn ctrl_c_to_the_process_group_leaves_no_process_and_no_shared_memory() {
    interrupt_leaves_nothing(true);
}
