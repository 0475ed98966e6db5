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
use support::{
    command, d3former_bin, launch_args, lines, parse, planned_by_pair, random_weights, real,
    register_json, register_learned_real, run, stderr, stdout, synth_pair_count, synth_set, t_text,
};

const PAIR: &str = support::REAL_PAIR;
/// Few RANSAC iterations keep every run short; the comparison is exact either way.
const ITERS: &str = "2000";
const TIMEOUT: Duration = Duration::from_secs(90);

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
        let child = command(&launch_args(input, out, &["--ransac-iters", ITERS]))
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

    /// [`Launch::wait`], checked to exit 0 (`what` leads the failure, the log follows): the
    /// results file and the log.
    fn finish(self, what: &str) -> (PathBuf, String) {
        let results = self.results();
        let (status, log) = self.wait();
        assert!(status.success(), "{what}:\n{log}");
        (results, log)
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
    let out = register_json(source, target, ITERS, &[]);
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

/// A generated set in `dir` and a launch on it into `dir/NAME`, checked to succeed (`what`
/// leads the failure): the set's root and its planned lines by pair.
fn synth_run(dir: &Path, name: &str, what: &str) -> (PathBuf, BTreeMap<u64, String>) {
    let root = synth_set(dir);
    let (results, _) = Launch::start(&root, &dir.join(name), &[]).finish(what);
    (root, planned_by_pair(&lines(&results)))
}

/// Every pair of `want` has the same outcome in `got`: the same error, or the same pose to
/// the bit (`what` says what was done to get `got`).
fn assert_same_outcomes(want: &BTreeMap<u64, String>, got: &BTreeMap<u64, String>, what: &str) {
    for (pair, line) in want {
        let other = &got[pair];
        match parse(line).get("error") {
            Some(err) => assert_eq!(parse(other).get("error"), Some(err), "pair {pair}"),
            None => assert_eq!(t_text(other), t_text(line), "pair {pair}: {what}"),
        }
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
    let (results, _) = launch.finish("launch failed");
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
    let (root, by_pair) = synth_run(dir.path(), "out", "launch failed");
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
    let (results, _) = launch.finish("launch with replicas failed");
    let replicated = planned_by_pair(&lines(&results));
    assert_eq!(replicated.len(), by_pair.len());
    assert_same_outcomes(&by_pair, &replicated, "replicas changed the result");
}

/// The learned path as processes (source -> backbone -> fedl -> rkdl -> pose -> sink, the
/// backbone feeding both fedl and rkdl) equals `register --method learned` bit for bit on the
/// real pair, with random indoor-small weights; once from the command line, once from a
/// pipeline TOML naming the method, model and preset.
#[test]
fn learned_pipeline_equals_register_bit_for_bit_on_the_real_pair() {
    let dir = tempfile::tempdir().unwrap();
    let weights = random_weights(dir.path());
    let w = weights.to_str().unwrap();
    let reg = register_learned_real(&weights);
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
    let cli = [
        "--method",
        "learned",
        "--model",
        w,
        "--preset",
        "indoor-small",
        "--estimator",
        "lgr",
    ];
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
        let (results, _) = launch.finish(&format!("{name}: launch failed"));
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

#[test]
fn sigkill_of_stages_mid_stream_still_gives_one_result_per_pair() {
    let dir = tempfile::tempdir().unwrap();
    let (root, want) = synth_run(dir.path(), "ref", "reference run failed");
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
    let (results, log) = launch.finish("launch failed after the kills");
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
    assert_same_outcomes(&want, &got, "differs after the restarts");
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
    let shm = || shm_of(&id);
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

/// A launch on the synthetic set with `toml` as the pipeline config; returns the run and the
/// number of planned pairs.
fn launch_with(dir: &Path, toml: &str, extra: &[&str]) -> (Launch, usize) {
    let root = synth_set(dir);
    let n = synth_pair_count(&root);
    let cfg = dir.join("pipeline.toml");
    std::fs::write(&cfg, toml).unwrap();
    let args = [&[cfg.to_str().unwrap()][..], extra].concat();
    let launch = Launch::start(&root, &dir.join("out"), &args);
    (launch, n)
}

/// The pipeline TOML whose pose stage is `sh -c SCRIPT` (its arguments those of the stage).
fn pose_command(script: &str) -> String {
    format!(
        "[stages.pose]\ncommand = [\"sh\", \"-c\", {}, \"sh\"]\n",
        serde_json::to_string(script).unwrap()
    )
}

/// The names of pipeline `id`'s files in /dev/shm.
fn shm_of(id: &str) -> Vec<String> {
    let prefix = format!("d3f_{id}_");
    std::fs::read_dir("/dev/shm")
        .expect("read /dev/shm")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&prefix))
        .collect()
}

/// Every planned pair has exactly one line: a pose, or RANSAC's own failure (a few of the
/// synthetic pairs fail at the tests' 2000 iterations, in any run), never a pipeline error.
fn assert_every_pair_registered(results: &Path, n: usize) {
    let all = lines(results);
    let by_pair = planned_by_pair(&all);
    assert_eq!(by_pair.len(), n, "one line per pair:\n{}", all.join("\n"));
    assert_eq!(all.len(), n, "no pair twice:\n{}", all.join("\n"));
    let mut posed = 0;
    for line in by_pair.values() {
        match parse(line)
            .get("error")
            .and_then(|e| e.as_str().map(String::from))
        {
            None => posed += 1,
            Some(e) => assert!(e.starts_with("registration failed: ransac"), "{line}"),
        }
    }
    assert!(posed > 0, "no pair of {n} registered");
}

#[test]
fn a_stage_resumed_after_sigstop_keeps_working() {
    // Linux ends a stopped process's epoll wait with EINTR on SIGCONT; the stage used to
    // take that for a stop request and exit 0, and nothing restarted it.
    let dir = tempfile::tempdir().unwrap();
    let (mut launch, n) = launch_with(dir.path(), "window = 1\n", &[]);
    launch.wait_lines(1);
    let pid = launch.stage_pid("match");
    signal(&pid.to_string(), "-STOP");
    std::thread::sleep(Duration::from_millis(1500));
    signal(&pid.to_string(), "-CONT");
    launch.wait_lines(n.min(2));
    assert!(alive(pid), "match exited after SIGCONT");
    assert_eq!(launch.stage_pid("match"), pid, "match was restarted");
    let (results, log) = launch.finish("launch failed");
    assert!(!log.contains("exited"), "a stage exited:\n{log}");
    assert_every_pair_registered(&results, n);
}

#[test]
fn a_stopped_stage_is_killed_by_the_heartbeat_watchdog_and_restarted() {
    let dir = tempfile::tempdir().unwrap();
    let toml = "window = 1\n[stages.match]\nhang_ms = 2000\n";
    let (mut launch, n) = launch_with(dir.path(), toml, &[]);
    launch.wait_lines(1);
    let pid = launch.stage_pid("match");
    let stopped = Instant::now();
    signal(&pid.to_string(), "-STOP");
    wait_until("match restarted", || {
        (launch.stage_pid("match") != pid).then_some(())
    });
    let after = stopped.elapsed();
    assert!(
        after >= Duration::from_millis(2000),
        "killed before its deadline, after {after:?}"
    );
    let (results, log) = launch.finish("launch failed");
    assert!(
        log.contains("stage match #0 sent no heartbeat") && log.contains("hung, killing it"),
        "no watchdog line:\n{log}"
    );
    assert!(
        log.contains("killed by the heartbeat watchdog"),
        "the restart does not say why:\n{log}"
    );
    assert!(!alive(pid));
    assert_every_pair_registered(&results, n);
}

#[test]
fn a_stage_that_exits_0_mid_run_is_restarted() {
    let dir = tempfile::tempdir().unwrap();
    let mark = dir.path().join("exited-once");
    // The first start signals readiness and exits 0; the restart runs the real stage.
    let script = format!(
        "if [ ! -e '{m}' ]; then : > '{m}'; echo $$ > \"$D3FORMER_READY_FILE\"; exit 0; fi; \
         exec '{bin}' stage pose \"$@\"",
        m = mark.display(),
        bin = d3former_bin().display()
    );
    let (launch, n) = launch_with(dir.path(), &pose_command(&script), &[]);
    let (results, log) = launch.finish("launch failed");
    assert!(mark.exists(), "the early-exit start did not run");
    assert!(
        log.contains("stage pose #0 exited (exit status: 0 while the run was not over)"),
        "the early exit was not taken for a failure:\n{log}"
    );
    assert_every_pair_registered(&results, n);
}

/// A pose stage that signals readiness and then sleeps for ever (no heartbeat, no output).
fn sleeping_pose(extra: &str) -> String {
    let script = "echo $$ > \"$D3FORMER_READY_FILE\"; exec sleep 100000";
    pose_command(script) + extra
}

/// The run ended with exit 1 and every planned pair has one line; the unfinished ones carry
/// an error that contains `why`.
fn assert_gave_up(status: ExitStatus, log: &str, results: &Path, n: usize, why: &str) {
    assert_eq!(status.code(), Some(1), "expected exit 1:\n{log}");
    let all = lines(results);
    let by_pair = planned_by_pair(&all);
    assert_eq!(by_pair.len(), n, "one line per pair:\n{}", all.join("\n"));
    assert_eq!(all.len(), n, "no pair twice:\n{}", all.join("\n"));
    for line in by_pair.values() {
        let err = parse(line)["error"]
            .as_str()
            .unwrap_or_default()
            .to_string();
        assert!(err.contains(why), "{line}");
    }
}

#[test]
fn a_stage_that_sleeps_for_ever_ends_the_run_with_an_error_line_per_pair() {
    let dir = tempfile::tempdir().unwrap();
    let toml = sleeping_pose("hang_ms = 1000\nmax_restarts = 1\nbackoff_ms = 10\n");
    let (launch, n) = launch_with(dir.path(), &toml, &[]);
    let results = launch.results();
    let (status, log) = launch.wait();
    assert!(log.contains("hung, killing it"), "{log}");
    assert_gave_up(status, &log, &results, n, "after 1 restarts");
}

/// Live mode with a pose stage that takes 5 s to start (longer than `live_idle_ms`, 3 s):
/// the sink waits for the first result instead of ending the run with every pair dropped
/// (what it did before, seen under load).
#[test]
fn live_mode_waits_for_a_slow_stage_to_start() {
    let dir = tempfile::tempdir().unwrap();
    let bin = d3former_bin();
    let script = format!("sleep 5; exec {} stage pose \"$@\"", bin.to_str().unwrap());
    let (launch, n) = launch_with(dir.path(), &pose_command(&script), &["--mode", "live"]);
    let (results, _) = launch.finish("launch failed");
    let all = lines(&results);
    let by_pair = planned_by_pair(&all);
    assert_eq!(by_pair.len(), n, "one line per pair:\n{}", all.join("\n"));
    let posed = by_pair
        .values()
        .filter(|l| parse(l).get("T_target_source").is_some())
        .count();
    assert!(posed > 0, "nothing posed:\n{}", all.join("\n"));
}

#[test]
fn re_sends_are_bounded_and_the_run_ends() {
    // The sleeping stage's hang deadline is an hour: the result watchdog gives up first.
    let dir = tempfile::tempdir().unwrap();
    let toml = format!(
        "watchdog_ms = 1000\nmax_resends = 2\n{}",
        sleeping_pose("hang_ms = 3600000\n")
    );
    let (launch, n) = launch_with(dir.path(), &toml, &[]);
    let results = launch.results();
    let (status, log) = launch.wait();
    assert!(
        log.contains("re-sending unfinished pairs (2 of 2)"),
        "{log}"
    );
    assert_gave_up(status, &log, &results, n, "after 2 re-sends");
}

/// Mode bits of `path` (no file: `None`).
fn mode(path: &Path) -> Option<u32> {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(path)
        .ok()
        .map(|m| m.permissions().mode() & 0o7777)
}

#[test]
fn two_pipelines_at_once_stay_apart_and_keep_their_files_private() {
    let dir = tempfile::tempdir().unwrap();
    let root = synth_set(dir.path());
    let n = synth_pair_count(&root);
    let cfg = dir.path().join("window1.toml");
    std::fs::write(&cfg, "window = 1\n").unwrap();
    let cfg = cfg.to_str().unwrap();
    let mut a = Launch::start(&root, &dir.path().join("a"), &[cfg]);
    let mut b = Launch::start(&root, &dir.path().join("b"), &[cfg]);
    let (pa, pb) = (a.pids(), b.pids());
    let (ida, idb) = (
        pa["pipeline"].as_str().unwrap().to_string(),
        pb["pipeline"].as_str().unwrap().to_string(),
    );
    assert_ne!(ida, idb, "two runs share a pipeline id");
    a.wait_lines(1);
    b.wait_lines(1);
    // While both run: every shared-memory file and the iceoryx2 root are the owner's only.
    for id in [&ida, &idb] {
        let shm = shm_of(id);
        assert!(!shm.is_empty(), "no shared memory of pipeline {id}");
        for f in shm.iter().map(|name| Path::new("/dev/shm").join(name)) {
            if let Some(m) = mode(&f) {
                assert_eq!(m & 0o077, 0, "{} is {m:o}", f.display());
            }
        }
        let iox = std::env::temp_dir().join("d3former-iox2").join(id);
        assert_eq!(mode(&iox), Some(0o700), "{}", iox.display());
    }
    let (ra, rb) = (a.results(), b.results());
    let ((sa, la), (sb, lb)) = (a.wait(), b.wait());
    assert!(sa.success() && sb.success(), "a:\n{la}\nb:\n{lb}");
    let (ga, gb) = (planned_by_pair(&lines(&ra)), planned_by_pair(&lines(&rb)));
    assert_eq!((ga.len(), gb.len()), (n, n));
    // Each run saw only its own messages: the same pairs, the same poses (or errors).
    assert_same_outcomes(&ga, &gb, "the two runs differ");
}

/// A tmpfs of `size` mounted on `dir` for the guard's life (root only; the test says so
/// rather than skip).
struct TinyDisk(PathBuf);

impl TinyDisk {
    fn mount(dir: &Path, size: &str) -> TinyDisk {
        std::fs::create_dir_all(dir).unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir)
            .status()
            .is_ok_and(|s| s.success());
        assert!(ok, "mount -t tmpfs failed: the disk-full test needs root");
        TinyDisk(dir.to_path_buf())
    }
}

impl Drop for TinyDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_ends_the_run_with_exit_2_naming_the_file_and_no_half_line() {
    let dir = tempfile::tempdir().unwrap();
    let root = synth_set(dir.path());
    let out = dir.path().join("full");
    // Two pages: the pids file and a few result lines, not eight (about 6 KB).
    let disk = TinyDisk::mount(&out, "8k");
    let launch = Launch::start(&root, &out, &[]);
    let log_path = launch.log.clone();
    let results = launch.results();
    // The log is beside `out`, on the big disk.
    assert!(!log_path.starts_with(&out));
    let (status, log) = launch.wait();
    assert_eq!(status.code(), Some(2), "expected exit 2:\n{log}");
    let results_name = results.display().to_string();
    assert!(
        log.contains(&format!("write {results_name}")) && log.contains("No space left on device"),
        "the error does not name the file:\n{log}"
    );
    // Every line in the file is whole JSON.
    let text = std::fs::read_to_string(&results).unwrap_or_default();
    assert!(
        text.is_empty() || text.ends_with('\n'),
        "half a line: {text:?}"
    );
    for line in text.lines() {
        serde_json::from_str::<Value>(line).unwrap_or_else(|e| panic!("{e}: {line}"));
    }
    // Stages stopped, nothing of the pipeline left in /dev/shm.
    let id = log
        .split("pipeline ")
        .nth(1)
        .and_then(|s| s.split(':').next())
        .expect("pipeline id in the log")
        .to_string();
    let leftover = shm_of(&id);
    assert!(leftover.is_empty(), "left in /dev/shm: {leftover:?}");
    let procs: Vec<String> = std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter_map(|e| std::fs::read(e.path().join("cmdline")).ok())
        .map(|c| String::from_utf8_lossy(&c).replace('\0', " "))
        .filter(|c| c.contains(&format!("--pipeline {id} ")))
        .collect();
    assert!(procs.is_empty(), "stage processes left: {procs:?}");
    drop(disk);
}

/// `d3former bench <what> ... --json F` in `dir`, its report.
fn bench_json(what: &str, dir: &Path, args: &[&str]) -> Value {
    let json_path = dir.join(format!("{what}.json"));
    let mut all = vec!["bench", what, "--dir", dir.to_str().unwrap(), "--json"];
    all.push(json_path.to_str().unwrap());
    all.extend_from_slice(args);
    let out = run(&all);
    assert!(
        out.status.success(),
        "bench {what} failed: {}",
        stderr(&out)
    );
    serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap()
}

/// `bench overload` at 350 pairs/s (10x what the pipeline does) for `seconds` in `mode`.
fn overload(dir: &Path, seconds: &str, mode: &str) -> Value {
    let args = [
        "--rate-hz",
        "350",
        "--seconds",
        seconds,
        "--mode",
        mode,
        "--clouds",
        "10",
    ];
    bench_json("overload", dir, &args)
}

/// Per process, RSS at the end at most 10 % + `slack_kb` above `early`'s.
fn assert_rss_flat(early: &Value, last: &Value, slack_kb: f64) {
    let by = |s: &Value| s["rss_kb_by_process"].as_object().unwrap().clone();
    let (b0, b1) = (by(early), by(last));
    for (name, kb) in &b1 {
        let (k0, k1) = (b0[name].as_f64().unwrap(), kb.as_f64().unwrap());
        assert!(k1 <= k0 * 1.10 + slack_kb, "{name}: RSS {k0} -> {k1} KB");
    }
}

#[test]
fn memory_files_and_shared_memory_stay_flat_over_a_long_stream_and_under_overload() {
    // One scratch folder: the small clouds are made once for the three runs.
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path();

    // Soak, the short form of `d3former bench soak` (README: 10,000 pairs, where the
    // growth of the sink that kept every pair's line and timings, 3-5 KB a pair, showed).
    // Past the sink's profile window (1024 pairs): files and /dev/shm exactly flat, and no
    // process growing by 10 % + 1 MB over 300 pairs (a leak of >= 10 KB a pair).
    let r = bench_json(
        "soak",
        dir,
        &["--pairs", "1400", "--every", "100", "--clouds", "10"],
    );
    assert_eq!(r["lines_planned"], 1400, "every pair one line");
    assert_eq!(
        (r["lines_total"].as_u64(), r["duplicates"].as_u64()),
        (Some(1400), Some(0))
    );
    let samples = r["samples"].as_array().unwrap();
    let early = samples
        .iter()
        .find(|s| s["pairs_done"].as_u64().unwrap() >= 1100)
        .expect("a sample after 1100 pairs");
    // The last sample taken while every process of `early` still ran: once the source has
    // sent its last frame it exits, and its files and segments go with it (CI sampled that
    // moment: 6 processes -> 5, 284 fds -> 185), which is the end of the stream, not a leak.
    let running = |s: &Value| {
        s["rss_kb_by_process"]
            .as_object()
            .map(|m| m.keys().cloned().collect::<Vec<_>>())
    };
    let last = samples
        .iter()
        .rev()
        .find(|s| running(s) == running(early))
        .unwrap();
    assert!(
        last["pairs_done"].as_u64().unwrap() >= 1300,
        "no sample after 1300 pairs with every process running: {last}"
    );
    // A leak grows with the pairs (256 and more between these samples); one or two more
    // descriptors at one sampling instant are a process's transient file (CI saw 296 -> 297
    // once, 2026-12-24, and not on the rerun).
    let (fds_early, fds_last) = (
        early["fds"].as_u64().unwrap(),
        last["fds"].as_u64().unwrap(),
    );
    assert!(
        fds_last <= fds_early + 2,
        "open files grew: {early} -> {last}"
    );
    // The segments' count and size are what a leak grows; their resident pages may still
    // grow as the stream touches sample slots for the first time (CI saw +28 KB).
    assert_eq!(
        (&early["shm_files"], &early["shm_bytes"]),
        (&last["shm_files"], &last["shm_bytes"]),
        "/dev/shm grew: {early} -> {last}"
    );
    assert_rss_flat(early, last, 1024.0);

    // Overload, live: 10x what the pipeline does. The joins kept every cloud whose pair a
    // live channel had dropped (match grew by 30 MB a second) before they were capped.
    let r = overload(dir, "8", "live");
    assert_eq!(
        r["lines_planned"], 2800,
        "every pair one line: {}",
        r["lines_planned"]
    );
    assert_eq!(r["duplicates"], 0);
    assert!(r["dropped"].as_u64().unwrap() > 0, "nothing dropped at 10x");
    assert!(r["posed"].as_u64().unwrap() + r["failed"].as_u64().unwrap() > 0);
    let samples = r["samples"].as_array().unwrap();
    // Sampling starts once the stages' pids are known: on a loaded machine the start takes
    // a few of the 8 seconds (5 samples were seen at load average 8).
    assert!(samples.len() >= 4, "{} samples", samples.len());
    // The first seconds fill the channels' buffers and grow their segments: compare the
    // second half of the run.
    assert_rss_flat(&samples[samples.len() / 2], samples.last().unwrap(), 2048.0);

    // Overload, lossless: held back by the window, nothing lost, memory bounded.
    let r = overload(dir, "2", "lossless");
    assert_eq!(
        (r["lines_planned"].as_u64(), r["dropped"].as_u64()),
        (Some(700), Some(0))
    );
    assert_eq!(r["duplicates"], 0);
    let samples = r["samples"].as_array().unwrap();
    assert!(samples.len() >= 4, "{} samples", samples.len());
    assert_rss_flat(&samples[samples.len() / 2], samples.last().unwrap(), 2048.0);
}
