//! The command line's habits, end to end with the built binary: failures as JSON under
//! `--json`, folders created, hints in failure messages, causes printed once, help text,
//! value enums, `--force`, logs (`-q` / `-v` / `RUST_LOG`, JSON lines from stages), the
//! progress bar only on a terminal, `synth --config` in TOML, `demo` cleaning up.

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;
use support::{d3former_bin, json, real, run, stderr, stdout};

const PAIR: &str = "3dmatch-redkitchen-0-6";

fn pair() -> (String, String) {
    let s = real(&format!("{PAIR}/source_cloud_bin_6.npy"));
    let t = real(&format!("{PAIR}/target_cloud_bin_0.npy"));
    (s.display().to_string(), t.display().to_string())
}

#[test]
fn failures_under_json_print_one_json_object_with_the_exit_code() {
    let (s, t) = pair();
    let missing = run(&["register", &s, "/nonexistent/cloud.ply", "--json"]);
    assert_eq!(missing.status.code(), Some(2));
    let v = json(&missing);
    assert_eq!(v["exit_code"], 2);
    assert!(
        v["error"]
            .as_str()
            .unwrap()
            .contains("/nonexistent/cloud.ply"),
        "{v}"
    );

    let failed = run(&["register", &s, &t, "--ransac-iters", "1", "--json"]);
    assert_eq!(failed.status.code(), Some(1), "stderr {}", stderr(&failed));
    let v = json(&failed);
    assert_eq!(v["exit_code"], 1);
    let err = v["error"].as_str().unwrap();
    assert!(
        err.contains("registration failed") && err.contains("--ransac-iters"),
        "{err}"
    );
    assert_eq!(
        err.matches("ransac:").count(),
        1,
        "the estimator is named once: {err}"
    );
    // The same message on stderr for a person, once.
    assert_eq!(
        stderr(&failed).matches("no valid hypothesis").count(),
        1,
        "{}",
        stderr(&failed)
    );
}

#[test]
fn out_aligned_creates_missing_folders_and_the_matrix_is_printed() {
    let (s, t) = pair();
    let dir = tempfile::tempdir().unwrap();
    let ply = dir.path().join("not").join("yet").join("aligned.ply");
    let out = run(&[
        "register",
        &s,
        &t,
        "--ransac-iters",
        "2000",
        "--out-aligned",
        ply.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "stderr: {}", stderr(&out));
    assert_eq!(
        stdout(&out).lines().count(),
        4,
        "the matrix: {}",
        stdout(&out)
    );
    assert!(d3former_common::io::read_cloud(&ply).unwrap().len() > 30_000);
}

#[test]
fn clouds_in_millimetres_fail_with_a_hint_about_units_extent_and_voxel_size() {
    let dir = tempfile::tempdir().unwrap();
    let (s, t) = pair();
    let mut paths = Vec::new();
    for (src, name) in [(&s, "s.npy"), (&t, "t.npy")] {
        let cloud = d3former_common::io::read_cloud(src).unwrap();
        let mm = d3former_common::PointCloud::new(
            cloud.points.iter().map(|p| p.map(|v| v * 1000.0)).collect(),
        );
        let path = dir.path().join(name);
        d3former_common::io::write_npy_cloud(&path, &mm).unwrap();
        paths.push(path.display().to_string());
    }
    let out = run(&["register", &paths[0], &paths[1]]);
    assert_eq!(out.status.code(), Some(1), "stderr {}", stderr(&out));
    let err = stderr(&out);
    for needle in [
        "correspondences",
        "metres",
        "millimetres",
        "--voxel-size",
        "the clouds span",
    ] {
        assert!(err.contains(needle), "no {needle:?} in: {err}");
    }
}

#[test]
fn a_cause_is_printed_once() {
    let out = run(&[
        "eval",
        "--benchmark",
        "3dmatch",
        "--root",
        "/nonexistent-root",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert_eq!(err.matches("No such file or directory").count(), 1, "{err}");
}

#[test]
fn top_level_help_lists_only_user_commands() {
    let out = run(&["--help"]);
    assert!(out.status.success());
    let help = stdout(&out);
    let commands: Vec<&str> = help
        .split("Commands:")
        .nth(1)
        .and_then(|rest| rest.split("Options:").next())
        .unwrap()
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    assert_eq!(
        commands,
        [
            "register", "eval", "synth", "train", "weights", "launch", "node", "bench", "demo",
            "help"
        ],
        "{help}"
    );
    for flag in ["--verbose", "--quiet"] {
        assert!(help.contains(flag), "{help}");
    }
}

/// The options the issue found without help text, and `launch --help` pointing at the TOML
/// keys instead of a source module. (A unit test, `cli::tests`, walks every option.)
#[test]
fn options_have_help_text_and_launch_help_lists_the_toml_keys() {
    let help = |cmd: &str| {
        let out = run(&[cmd, "--help"]);
        assert!(out.status.success());
        stdout(&out)
    };
    let launch = help("launch");
    assert!(!launch.contains("pipeline::config"), "{launch}");
    for key in [
        "replicas = 1",
        "window = 4",
        "restart = \"on-failure\"",
        "lossless: every pair gets a result",
        "RANSAC iterations",
    ] {
        assert!(
            launch.contains(key),
            "launch --help lacks {key:?}:\n{launch}"
        );
    }
    let eval = help("eval");
    let line = eval
        .lines()
        .skip_while(|l| !l.contains("--voxel-size"))
        .take(2)
        .collect::<String>();
    assert!(line.contains("Voxel size in metres"), "{eval}");
}

#[test]
fn closed_sets_of_values_are_refused_while_parsing_with_the_valid_values() {
    let (s, t) = pair();
    let cases: [&[&str]; 5] = [
        &["launch", "--input", "x", "--output", "y", "--method", "icp"],
        &[
            "launch",
            "--input",
            "x",
            "--output",
            "y",
            "--estimator",
            "icp",
        ],
        &["register", &s, &t, "--estimator", "icp"],
        &["eval", "--benchmark", "kitty", "--root", "x"],
        &["demo", "--method", "icp"],
    ];
    for args in cases {
        let out = run(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(
            stderr(&out).contains("possible values:"),
            "{args:?}: {}",
            stderr(&out)
        );
    }
}

#[test]
fn register_samples_subsets_fpfh_correspondences() {
    let (s, t) = pair();
    let all = json(&run(&[
        "register",
        &s,
        &t,
        "--ransac-iters",
        "2000",
        "--json",
    ]));
    let some = json(&run(&[
        "register",
        &s,
        &t,
        "--ransac-iters",
        "2000",
        "--samples",
        "200",
        "--json",
    ]));
    assert!(all["num_correspondences"].as_u64().unwrap() > 200, "{all}");
    assert_eq!(some["num_correspondences"], 200, "{some}");
    let again = json(&run(&[
        "register",
        &s,
        &t,
        "--ransac-iters",
        "2000",
        "--samples",
        "200",
        "--json",
    ]));
    assert_eq!(
        again["T_target_source"], some["T_target_source"],
        "seeded: same subset, same pose"
    );
}

fn launch_cmd(out: &Path, extra: &[&str]) -> Command {
    let mut cmd = Command::new(d3former_bin());
    cmd.args([
        "launch",
        "--input",
        real(PAIR).to_str().unwrap(),
        "--output",
        out.to_str().unwrap(),
    ]);
    cmd.args(["--ransac-iters", "2000"]).args(extra);
    cmd
}

#[test]
fn launch_refuses_to_overwrite_results_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let first = launch_cmd(&out, &[]).output().unwrap();
    assert!(first.status.success(), "{}", stderr(&first));
    let before = std::fs::read_to_string(out.join("results.jsonl")).unwrap();
    let again = launch_cmd(&out, &[]).output().unwrap();
    assert_eq!(again.status.code(), Some(2), "{}", stderr(&again));
    assert!(stderr(&again).contains("--force"), "{}", stderr(&again));
    assert_eq!(
        std::fs::read_to_string(out.join("results.jsonl")).unwrap(),
        before,
        "results untouched"
    );
    let forced = launch_cmd(&out, &["--force"]).output().unwrap();
    assert!(forced.status.success(), "{}", stderr(&forced));
    assert_eq!(
        std::fs::read_to_string(out.join("results.jsonl"))
            .unwrap()
            .lines()
            .count(),
        1
    );
    // --samples is the learned pipeline's; with FPFH it is an error, not ignored.
    let samples = launch_cmd(&dir.path().join("s"), &["--samples", "250"])
        .output()
        .unwrap();
    assert_eq!(samples.status.code(), Some(2));
    assert!(
        stderr(&samples).contains("--method learned"),
        "{}",
        stderr(&samples)
    );
}

/// Log lines: info by default, none with `-q`, debug with `-v` (and from `RUST_LOG`), and
/// the stage processes' lines are JSON objects naming their stage.
#[test]
fn logs_follow_verbosity_flags_and_rust_log_and_stages_log_json() {
    let dir = tempfile::tempdir().unwrap();
    let plain = launch_cmd(&dir.path().join("a"), &[])
        .env_remove("RUST_LOG")
        .output()
        .unwrap();
    assert!(plain.status.success(), "{}", stderr(&plain));
    assert!(
        stderr(&plain).contains("INFO") && stderr(&plain).contains("1 pairs"),
        "{}",
        stderr(&plain)
    );
    assert!(!stderr(&plain).contains("DEBUG"), "{}", stderr(&plain));
    // No progress bar: stderr is a pipe here.
    assert!(
        !stderr(&plain).contains("pairs/s") && !stderr(&plain).contains('\r'),
        "{}",
        stderr(&plain)
    );

    let quiet = launch_cmd(&dir.path().join("b"), &["-q"])
        .env_remove("RUST_LOG")
        .output()
        .unwrap();
    assert!(quiet.status.success());
    assert!(!stderr(&quiet).contains("INFO"), "{}", stderr(&quiet));

    for (name, flags, env) in [
        ("c", &["-v"][..], None),
        ("d", &[][..], Some("d3former=debug")),
    ] {
        let mut cmd = launch_cmd(&dir.path().join(name), flags);
        match env {
            Some(v) => cmd.env("RUST_LOG", v),
            None => cmd.env_remove("RUST_LOG"),
        };
        let verbose = cmd.output().unwrap();
        assert!(verbose.status.success(), "{}", stderr(&verbose));
        let err = stderr(&verbose);
        let stage_lines: Vec<Value> = err
            .lines()
            .filter_map(|l| serde_json::from_str::<Value>(l).ok())
            .collect();
        let ready: Vec<&str> = stage_lines
            .iter()
            .filter(|v| v["message"] == "ready" && v["level"] == "DEBUG")
            .filter_map(|v| v["span"]["stage"].as_str())
            .collect();
        for stage in ["source", "describe", "match", "pose", "sink"] {
            assert!(
                ready.contains(&stage),
                "{name}: no JSON 'ready' line from {stage}:\n{err}"
            );
        }
    }
}

/// Under a pseudo-terminal (`script`) the bar is drawn: pairs done / total and the rate.
#[test]
fn launch_draws_a_progress_bar_on_a_terminal() {
    assert!(
        Path::new("/usr/bin/script").exists(),
        "util-linux `script` is needed to give launch a terminal"
    );
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let cmd = format!(
        "{} launch --input {} --output {} --ransac-iters 2000",
        d3former_bin().display(),
        real(PAIR).display(),
        out.display()
    );
    let typescript = dir.path().join("typescript");
    let status = Command::new("script")
        .args(["-qfec", &cmd, typescript.to_str().unwrap()])
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", stderr(&status));
    let screen = String::from_utf8_lossy(&std::fs::read(&typescript).unwrap()).into_owned();
    assert!(
        screen.contains("/1 pairs"),
        "no bar on the terminal:\n{screen}"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("results.jsonl"))
            .unwrap()
            .lines()
            .count(),
        1
    );
}

#[test]
fn synth_config_is_toml_and_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let printed = run(&["synth", "indoor", "--print-config", "--scenes", "3"]);
    assert!(printed.status.success(), "{}", stderr(&printed));
    let text = stdout(&printed);
    assert!(text.contains("scenes = 3"), "{text}");
    let file = dir.path().join("indoor.toml");
    std::fs::write(&file, &text).unwrap();
    let again = run(&[
        "synth",
        "indoor",
        "--print-config",
        "--config",
        file.to_str().unwrap(),
        "--scenes",
        "3",
    ]);
    assert!(again.status.success(), "{}", stderr(&again));
    assert_eq!(
        stdout(&again),
        text,
        "the printed TOML reads back to the same configuration"
    );
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "scenes = \"many\"\n").unwrap();
    let out = run(&[
        "synth",
        "indoor",
        "--print-config",
        "--config",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("bad.toml"), "{}", stderr(&out));
}

fn demo_leftovers(tmp: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(tmp)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("d3former-demo")
        })
        .collect()
}

#[test]
fn demo_removes_its_temp_folder_and_keeps_an_out_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let out = Command::new(d3former_bin())
        .args(["demo", "--ransac-iters", "5000"])
        .env("TMPDIR", tmp.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stdout(&out).contains("pose error"), "{}", stdout(&out));
    assert!(
        demo_leftovers(tmp.path()).is_empty(),
        "{:?}",
        demo_leftovers(tmp.path())
    );

    let kept = tmp.path().join("kept");
    let args = [
        "demo",
        "--ransac-iters",
        "5000",
        "--out",
        kept.to_str().unwrap(),
    ];
    let out = Command::new(d3former_bin())
        .args(args)
        .env("TMPDIR", tmp.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(kept.join("results.jsonl").is_file() && kept.join("pair/source.npy").is_file());
    let again = Command::new(d3former_bin())
        .args(args)
        .env("TMPDIR", tmp.path())
        .output()
        .unwrap();
    assert_eq!(
        again.status.code(),
        Some(2),
        "a second demo into the same --out needs --force"
    );
}
