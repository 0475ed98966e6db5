//! One pipeline over two "hosts" on this machine, linked by Zenoh over TCP.
//!
//! Each host is a network namespace (`ip netns`, one end of a veth pair, an address the
//! test assigns) with its own `/dev/shm` (a private tmpfs in its own mount namespace,
//! `unshare --mount`) and its own temp dir (`TMPDIR`, which holds the iceoryx2 root and the
//! run files), so nothing passes between hosts except over the network. Host `a` runs
//! `d3former launch` (source, sink and the stages not placed elsewhere); host `b` runs
//! `d3former node --name b`.
//!
//! - the learned pipeline with `fedl` on b, and with `backbone` and `fedl` on b, gives
//!   `T_target_source` bit for bit equal to `register --method learned`; FEDL as two
//!   replicas, one per host, gives the one-host run's poses;
//! - with `fedl` on b and the source at 2 pairs/s, each compared pair by pair with the
//!   undisturbed one-host run: SIGKILL of the node mid-stream and a new node 2 s later;
//!   SIGKILL of the remote `fedl` process (its node restarts it); the link taken down for
//!   5 s: every pair exactly one line, the same bits;
//! - a malformed message sent on host b onto `fedl`, which crosses to host a, becomes an
//!   error record there;
//! - live mode at 50 pairs/s across hosts: stale frames dropped, every pair one line.
//!
//! The namespaces need root. Without it (or where the kernel refuses namespaces) each test
//! prints `SKIPPED (...)` and passes as skipped; under CI (`CI=true`, which runs as root) a
//! missing tool (`ip`) fails.

mod support;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use serde_json::Value;
use support::{
    assert_contains_all, d3former_bin, launch_args, lines, parse, planned_by_pair, random_weights,
    real, register_learned_real, run_ok, stderr, stdout, synth_pair_count, synth_set, t_text,
};

const PAIR: &str = support::REAL_PAIR;
const ADDR_A: &str = "10.77.0.1";
const ADDR_B: &str = "10.77.0.2";
const TIMEOUT: Duration = Duration::from_secs(300);

static NETS: AtomicUsize = AtomicUsize::new(0);

fn sh(args: &[&str]) -> Result<(), String> {
    let out = Command::new(args[0])
        .args(&args[1..])
        .output()
        .map_err(|e| format!("{}: {e}", args.join(" ")))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "{}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr)
        ))
    }
}

/// Two hosts: namespaces with a veth pair between them.
struct Net {
    ns: [String; 2],
    veth: [String; 2],
    tmp: [tempfile::TempDir; 2],
    children: Vec<Child>,
}

impl Net {
    /// `None` (after saying why) when this machine cannot make namespaces.
    fn new(test: &str) -> Option<Net> {
        // SAFETY: geteuid(2) has no preconditions and cannot fail.
        let why = if unsafe { libc::geteuid() } != 0 {
            Some("needs root for network namespaces".to_string())
        } else {
            None
        };
        let k = NETS.fetch_add(1, Ordering::Relaxed);
        let tag = format!("{}{k}", std::process::id() % 100_000);
        let net = Net {
            ns: [format!("d3fa{tag}"), format!("d3fb{tag}")],
            veth: [format!("d3va{tag}"), format!("d3vb{tag}")],
            tmp: [tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap()],
            children: Vec::new(),
        };
        let setup = why.map(Err).unwrap_or_else(|| net.setup());
        match setup {
            Ok(()) => Some(net),
            Err(e) => {
                // Not root, or a container that may not make namespaces: skipped, loudly.
                // Root with the tools missing (no `ip`) is a broken machine under CI.
                let not_permitted = e.contains("needs root")
                    || e.contains("Operation not permitted")
                    || e.contains("Permission denied");
                assert!(
                    not_permitted || std::env::var("CI").as_deref() != Ok("true"),
                    "{test}: cannot build the hosts under CI: {e}"
                );
                eprintln!("{test}: SKIPPED ({e})");
                None
            }
        }
    }

    fn setup(&self) -> Result<(), String> {
        let [a, b] = &self.ns;
        let [va, vb] = &self.veth;
        sh(&["ip", "netns", "add", a])?;
        sh(&["ip", "netns", "add", b])?;
        sh(&[
            "ip", "link", "add", va, "netns", a, "type", "veth", "peer", "name", vb, "netns", b,
        ])?;
        for (ns, dev, addr) in [(a, va, ADDR_A), (b, vb, ADDR_B)] {
            sh(&[
                "ip",
                "-n",
                ns,
                "addr",
                "add",
                &format!("{addr}/24"),
                "dev",
                dev,
            ])?;
            sh(&["ip", "-n", ns, "link", "set", dev, "up"])?;
            sh(&["ip", "-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(())
    }

    /// `d3former ARGS` on host `h` (0: a, 1: b): its namespace, a fresh `/dev/shm`, its
    /// own TMPDIR.
    fn cmd(&self, h: usize, args: &[&str]) -> Command {
        let mut c = Command::new("ip");
        c.args([
            "netns",
            "exec",
            &self.ns[h],
            "unshare",
            "--mount",
            "--propagation",
            "private",
        ])
        .args([
            "sh",
            "-c",
            "mount -t tmpfs -o mode=1777 tmpfs /dev/shm && exec \"$@\"",
            "sh",
        ])
        .arg(d3former_bin())
        .args(args)
        .env("TMPDIR", self.tmp[h].path())
        .stdin(Stdio::null());
        c
    }

    /// `d3former node --name b` on host b, its log in `log`.
    fn start_node(&mut self, log: &Path) {
        let err = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)
            .unwrap();
        let child = self
            .cmd(
                1,
                &[
                    "node",
                    "--name",
                    "b",
                    "--connect",
                    &format!("tcp/{ADDR_A}:7447"),
                ],
            )
            .stdout(Stdio::null())
            .stderr(err)
            .spawn()
            .expect("spawn d3former node");
        self.children.push(child);
    }

    /// The node's process (the `d3former` inside `ip netns exec` / `unshare` / `sh`,
    /// which exec each other, so it is the child itself).
    fn node_pid(&self) -> u32 {
        self.children.last().expect("a node").id()
    }

    fn link(&self, up: bool) {
        sh(&[
            "ip",
            "-n",
            &self.ns[1],
            "link",
            "set",
            &self.veth[1],
            if up { "up" } else { "down" },
        ])
        .unwrap();
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        for c in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
        for ns in &self.ns {
            let _ = sh(&["ip", "netns", "del", ns]);
        }
    }
}

/// The pid of the `d3former stage STAGE --pipeline ID` process, from `/proc`.
fn stage_pid(pipeline: &str, stage: &str) -> Option<i32> {
    let want = ["stage", stage, "--pipeline", pipeline];
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|e| {
        let pid: i32 = e.file_name().to_str()?.parse().ok()?;
        let cmdline = std::fs::read(e.path().join("cmdline")).ok()?;
        let args: Vec<String> = cmdline
            .split(|&b| b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        args.windows(4).any(|w| w == want).then_some(pid)
    })
}

/// The pipeline TOML: learned, `placed` stages on host b.
fn toml(dir: &Path, w: &Path, placed: &[&str], extra: &str) -> PathBuf {
    let mut text = format!(
        "method = \"learned\"\nmodel = {:?}\npreset = \"indoor-small\"\nestimator = \"lgr\"\n\
         host = \"a\"\nnode_timeout_ms = 60000\n{extra}\n[link]\nlisten = [\"tcp/{ADDR_A}:7447\"]\n",
        w.to_str().unwrap()
    );
    for stage in placed {
        text.push_str(&format!("[stages.{stage}]\nhost = \"b\"\n"));
    }
    let path = dir.join(format!("hosts-{}-{}.toml", placed.join("-"), extra.len()));
    std::fs::write(&path, text).unwrap();
    path
}

/// `d3former launch` on host a, in the background.
fn launch(
    net: &Net,
    pipeline: &Path,
    input: &Path,
    out: &Path,
    extra: &[&str],
) -> (Child, PathBuf) {
    let log = out.with_extension("log");
    let mut args = vec![
        "launch",
        pipeline.to_str().unwrap(),
        "--input",
        input.to_str().unwrap(),
        "--output",
        out.to_str().unwrap(),
        "--no-progress",
    ];
    args.extend_from_slice(extra);
    // stdout too: the sink prints the stage table there.
    let file = std::fs::File::create(&log).unwrap();
    let child = net
        .cmd(0, &args)
        .stdout(file.try_clone().unwrap())
        .stderr(file)
        .spawn()
        .expect("spawn d3former launch");
    (child, log)
}

fn wait(mut child: Child, log: &Path) -> (ExitStatus, String) {
    let deadline = Instant::now() + TIMEOUT;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return (status, std::fs::read_to_string(log).unwrap_or_default());
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!(
                "launch still running after {TIMEOUT:?}:\n{}",
                std::fs::read_to_string(log).unwrap_or_default()
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn a_pipeline_with_stages_on_another_host_equals_register_bit_for_bit() {
    let Some(mut net) = Net::new("bit_for_bit") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let w = random_weights(dir.path());
    let reg = register_learned_real(&w);
    assert!(reg.status.success(), "register: {}", stderr(&reg));
    let expected = t_text(&stdout(&reg));
    net.start_node(&dir.path().join("node.log"));
    for placed in [&["fedl"][..], &["backbone", "fedl"][..]] {
        let pipeline = toml(dir.path(), &w, placed, "");
        let out = dir.path().join(format!("out-{}", placed.join("-")));
        let trace = dir.path().join(format!("trace-{}.json", placed.join("-")));
        let (child, log) = launch(
            &net,
            &pipeline,
            &real(PAIR),
            &out,
            &["--trace", trace.to_str().unwrap()],
        );
        let (status, log) = wait(child, &log);
        let node_log = std::fs::read_to_string(dir.path().join("node.log")).unwrap_or_default();
        assert!(
            status.success(),
            "{placed:?} on b: launch failed:\n{log}\nnode:\n{node_log}"
        );
        let results = planned_by_pair(&lines(&out.join("results.jsonl")));
        assert_eq!(results.len(), 1, "{placed:?}: one pair, one line");
        let v = parse(&results[&0]);
        assert!(v.get("error").is_none(), "{placed:?}: {v}");
        assert_eq!(
            t_text(&results[&0]),
            expected,
            "{placed:?} on host b: the pipeline and register differ"
        );
        // The messages did cross: the launcher's link table counts frames both ways, the
        // stage table has the link's timing and the trace a track for it.
        assert_contains_all(
            &log,
            &["fedl in from b", "pairs out"],
            &format!("{placed:?}: no link table in the launcher's log"),
        );
        assert_contains_all(
            &log,
            &["link_fedl "],
            &format!("{placed:?}: no link_fedl row"),
        );
        let trace = std::fs::read_to_string(&trace).unwrap();
        assert!(
            trace.contains("link fedl (between hosts)")
                && trace.contains("link_fedl (pair 0)")
                && trace.contains("fedl in from b: 1 frames,"),
            "{placed:?}: no link track in the trace"
        );
    }
}

/// Each pair's `T_target_source` text (or error) from an undisturbed run of `pipeline`
/// on one host.
fn one_host_run_with(dir: &Path, root: &Path, extra: &[&str]) -> BTreeMap<u64, String> {
    let out = dir.join("one-host");
    let extra = [&["--no-progress", "--force"][..], extra].concat();
    run_ok(&launch_args(root, &out, &extra));
    outcomes(&out.join("results.jsonl"))
}

/// Planned pair -> its `T_target_source` text or its error.
fn outcomes(results: &Path) -> BTreeMap<u64, String> {
    planned_by_pair(&lines(results))
        .into_iter()
        .map(|(pair, line)| {
            let v = parse(&line);
            let what = match v.get("error").and_then(Value::as_str) {
                Some(e) => format!("error: {e}"),
                None => t_text(&line),
            };
            (pair, what)
        })
        .collect()
}

/// Waits until `results` has at least `n` lines (the launcher must still run).
fn wait_lines(child: &mut Child, results: &Path, n: usize, log: &Path) {
    let deadline = Instant::now() + TIMEOUT;
    while lines(results).len() < n {
        if let Ok(Some(status)) = child.try_wait() {
            panic!(
                "launch exited ({status}) before {n} lines:\n{}",
                std::fs::read_to_string(log).unwrap_or_default()
            );
        }
        assert!(Instant::now() < deadline, "no {n} lines after {TIMEOUT:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Every planned pair has exactly one line, with the pose (or the registration error) of
/// the undisturbed one-host run, bit for bit.
fn assert_every_pair_once(results: &Path, expected: &BTreeMap<u64, String>, what: &str) {
    let got = outcomes(results);
    assert_eq!(
        got.len(),
        expected.len(),
        "{what}: every pair one line:\n{}",
        lines(results).join("\n")
    );
    for (pair, want) in expected {
        assert_eq!(
            &got[pair], want,
            "{what}: pair {pair} differs from the one-host run"
        );
    }
}

/// What a faulted run left: the launcher's and the node's logs, the result lines, and the
/// hosts and files, kept until the test is over (an injector may still run in host b).
struct Finished {
    log: String,
    node: String,
    lines: Vec<String>,
    _net: Net,
    _dir: tempfile::TempDir,
}

/// A fault test's setup: a generated 8-pair set, random weights, the one-host run's
/// outcomes, the node up, and the learned pipeline launched with `fedl` on host b and the
/// source at 2 pairs/s (so that a fault lands mid-stream); returns after the first line.
struct Faulted {
    net: Net,
    dir: tempfile::TempDir,
    expected: BTreeMap<u64, String>,
    child: Child,
    log: PathBuf,
    out: PathBuf,
    node_log: PathBuf,
}

impl Faulted {
    fn start(test: &str, mode: &str) -> Option<Faulted> {
        let mut net = Net::new(test)?;
        let dir = tempfile::tempdir().unwrap();
        let root = synth_set(dir.path());
        let w = random_weights(dir.path());
        let rate = "rate_hz = 2.0";
        let local = toml(dir.path(), &w, &[], rate);
        let expected = one_host_run_with(dir.path(), &root, &[local.to_str().unwrap()]);
        assert_eq!(expected.len(), synth_pair_count(&root));
        let node_log = dir.path().join("node.log");
        net.start_node(&node_log);
        let out = dir.path().join("out");
        let pipeline = toml(dir.path(), &w, &["fedl"], rate);
        let (mut child, log) = launch(&net, &pipeline, &root, &out, &["--mode", mode]);
        wait_lines(&mut child, &out.join("results.jsonl"), 1, &log);
        Some(Faulted {
            net,
            dir,
            expected,
            child,
            log,
            out,
            node_log,
        })
    }

    fn results(&self) -> PathBuf {
        self.out.join("results.jsonl")
    }

    /// The pipeline id, from the launcher's process list.
    fn pipeline(&self) -> String {
        let pids = std::fs::read_to_string(self.out.join("results.pids.json")).unwrap();
        let pids: Value = serde_json::from_str(&pids).unwrap();
        pids["pipeline"].as_str().unwrap().to_string()
    }

    /// Waits for the launcher; panics with both logs unless it succeeded, and unless every
    /// planned pair has the one-host run's outcome (`what` names the fault).
    fn finish(self, what: &str) -> Finished {
        let results = self.results();
        let (status, log) = wait(self.child, &self.log);
        let node = std::fs::read_to_string(&self.node_log).unwrap_or_default();
        assert!(status.success(), "launch failed:\n{log}\nnode:\n{node}");
        assert_every_pair_once(&results, &self.expected, what);
        Finished {
            log,
            node,
            lines: lines(&results),
            _net: self.net,
            _dir: self.dir,
        }
    }
}

#[test]
fn the_remote_node_killed_mid_stream_and_started_again_leaves_one_result_per_pair() {
    let Some(mut f) = Faulted::start("node_sigkill", "lossless") else {
        return;
    };
    // SAFETY: kill(2) on a pid this test started.
    unsafe { libc::kill(f.net.node_pid() as i32, libc::SIGKILL) };
    std::thread::sleep(Duration::from_secs(2));
    let node_log = f.node_log.clone();
    f.net.start_node(&node_log);
    let done = f.finish("node killed");
    assert_contains_all(
        &done.log,
        &["node b is gone", "node b back"],
        "the launcher did not see the node go and come back",
    );
}

#[test]
fn a_remote_stage_killed_mid_stream_is_restarted_by_its_node() {
    let Some(f) = Faulted::start("remote_stage_sigkill", "lossless") else {
        return;
    };
    let pipeline = f.pipeline();
    // The fedl process on host b (same pid namespace: the hosts differ in network and mounts).
    let pid =
        stage_pid(&pipeline, "fedl").unwrap_or_else(|| panic!("no fedl process of {pipeline}"));
    // SAFETY: kill(2) on a stage process of this test's pipeline.
    unsafe { libc::kill(pid, libc::SIGKILL) };
    let done = f.finish("remote stage killed");
    assert_contains_all(
        &done.node,
        &["stage fedl #0 exited", "restart 1"],
        "the node did not restart its stage",
    );
}

#[test]
fn the_link_down_for_5_s_delays_the_results_and_loses_none() {
    let Some(f) = Faulted::start("link_down", "lossless") else {
        return;
    };
    f.net.link(false);
    std::thread::sleep(Duration::from_secs(5));
    let during = lines(&f.results()).len();
    f.net.link(true);
    let n = f.expected.len();
    f.finish("link down 5 s");
    assert!(
        during < n,
        "the stream was over before the link came back ({during} of {n} lines)"
    );
}

#[test]
fn a_malformed_message_that_crosses_hosts_becomes_an_error_record() {
    let Some(f) = Faulted::start("malformed", "lossless") else {
        return;
    };
    // The injector runs on host b inside the node's namespaces (its /dev/shm) and sends, on
    // `fedl` (fedl on b -> rkdl on a: it crosses the link), a message whose tensor table
    // points past its payload.
    let pipeline = f.pipeline();
    let spec = f.net.tmp[1]
        .path()
        .join(format!("d3former-part-{pipeline}-b"))
        .join("run.json");
    let inject = Command::new("nsenter")
        .args([
            "--target",
            &f.net.node_pid().to_string(),
            "--mount",
            "--net",
            "--",
        ])
        .arg(d3former_bin())
        .args([
            "debug",
            "inject",
            "--run",
            spec.to_str().unwrap(),
            "--channel",
            "fedl",
            "--defect",
            "bounds",
            "--pair",
            "1000000",
        ])
        .env("TMPDIR", f.net.tmp[1].path())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn nsenter d3former debug inject");
    let done = f.finish("malformed message");
    let all = &done.lines;
    let inject = inject.wait_with_output().unwrap();
    assert!(
        inject.status.success(),
        "inject failed: {}",
        String::from_utf8_lossy(&inject.stderr)
    );
    let bad = all
        .iter()
        .map(|l| parse(l))
        .find(|v| v["pair"].as_u64() == Some(1_000_000))
        .unwrap_or_else(|| panic!("no record for the injected pair:\n{}", all.join("\n")));
    assert_eq!(bad["unplanned"], true);
    let err = bad["error"].as_str().unwrap();
    assert!(
        err.contains("fedl") && err.contains("beyond payload"),
        "{err}"
    );
}

/// Live mode across hosts: a source far faster than the pipeline; stale frames are dropped
/// (at the links and the stages), every pair still gets exactly one line, the run ends.
#[test]
fn live_mode_across_hosts_drops_stale_frames_and_every_pair_gets_one_line() {
    let Some(net) = Net::new("live") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let root = synth_set(dir.path());
    let w = random_weights(dir.path());
    // Two samples per channel and link: a third frame while two wait replaces the oldest.
    let pipeline = toml(
        dir.path(),
        &w,
        &["fedl"],
        "rate_hz = 50.0\n[qos]\nbuffer = 2\n",
    );
    let out = dir.path().join("out");
    let mut net = net;
    net.start_node(&dir.path().join("node.log"));
    let (child, log) = launch(&net, &pipeline, &root, &out, &["--mode", "live"]);
    let (status, log) = wait(child, &log);
    assert!(status.success(), "live launch failed:\n{log}");
    let all = lines(&out.join("results.jsonl"));
    let planned = planned_by_pair(&all);
    assert_eq!(planned.len(), synth_pair_count(&root), "{}", all.join("\n"));
    let posed = planned
        .values()
        .filter(|l| parse(l).get("error").is_none())
        .count();
    let dropped = planned
        .values()
        .filter(|l| {
            parse(l)["error"]
                .as_str()
                .is_some_and(|e| e.contains("dropped"))
        })
        .count();
    assert!(posed >= 1, "nothing got through:\n{}", all.join("\n"));
    assert!(
        dropped >= 1,
        "nothing was dropped at 50 pairs/s:\n{}",
        all.join("\n")
    );
}

/// FEDL replicas by pair id, one on each host: every pair of a generated set gets the pose
/// of the one-host run, bit for bit.
#[test]
fn fedl_replicas_spread_over_two_hosts_give_the_one_host_poses() {
    let Some(mut net) = Net::new("fedl_replicas") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let root = synth_set(dir.path());
    let w = random_weights(dir.path());
    let local = toml(dir.path(), &w, &[], "");
    let expected = one_host_run_with(dir.path(), &root, &[local.to_str().unwrap()]);
    assert_eq!(expected.len(), synth_pair_count(&root));
    let spread = toml(
        dir.path(),
        &w,
        &[],
        "[stages.fedl]\nreplicas = 2\nhosts = [\"a\", \"b\"]\n",
    );
    net.start_node(&dir.path().join("node.log"));
    let out = dir.path().join("out");
    let (child, log) = launch(&net, &spread, &root, &out, &[]);
    let (status, log) = wait(child, &log);
    assert!(status.success(), "launch failed:\n{log}");
    assert!(log.contains("fedl in from b"), "no fedl link:\n{log}");
    assert_every_pair_once(&out.join("results.jsonl"), &expected, "fedl replicas a + b");
}

/// A node runs only its own stages: a request naming a `command` for a stage placed there
/// is refused, and the launch fails saying so.
#[test]
fn a_node_refuses_to_run_a_stage_command_it_was_not_allowed() {
    let Some(mut net) = Net::new("command_refused") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let w = random_weights(dir.path());
    let pipeline = toml(
        dir.path(),
        &w,
        &[],
        "[stages.fedl]\nhost = \"b\"\ncommand = [\"/bin/sh\", \"-c\", \"exit 0\"]\n",
    );
    net.start_node(&dir.path().join("node.log"));
    let out = dir.path().join("out");
    let (child, log) = launch(&net, &pipeline, &real(PAIR), &out, &[]);
    let (status, log) = wait(child, &log);
    assert!(!status.success(), "the launch went on:\n{log}");
    assert!(log.contains("--allow-commands"), "{log}");
}
