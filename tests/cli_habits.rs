//! The command line's habits, end to end with the built binary: failures as JSON under
//! `--json`, folders created, hints in failure messages, causes printed once, help text,
//! value enums, `--force`, logs (`-q` / `-v` / `RUST_LOG`, JSON lines from stages), the
//! progress bar only on a terminal, `synth --config` in TOML, `demo` cleaning up.

mod support;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;
use support::{
    assert_exit, assert_stderr_has, command, d3former_bin, json, launch_args, real, real_pair_args,
    run, run_expect, run_json, run_ok, stderr, stdout, REAL_PAIR as PAIR,
};

fn pair() -> (String, String) {
    let [s, t, _] = real_pair_args();
    (s, t)
}

/// Lines of `out`/results.jsonl.
fn result_lines(out: &Path) -> usize {
    std::fs::read_to_string(out.join("results.jsonl"))
        .unwrap()
        .lines()
        .count()
}

#[test]
fn failures_under_json_print_one_json_object_with_the_exit_code() {
    let (s, t) = pair();
    let missing = run(&["register", &s, "/nonexistent/cloud.ply", "--json"]);
    assert_exit(&missing, 2);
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
    assert_exit(&failed, 1);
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
    let ply_arg = ply.to_str().unwrap();
    let out = run_ok(&[
        "register",
        &s,
        &t,
        "--ransac-iters",
        "2000",
        "--out-aligned",
        ply_arg,
    ]);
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
    let needles = [
        "correspondences",
        "metres",
        "millimetres",
        "--voxel-size",
        "the clouds span",
    ];
    run_expect(&["register", &paths[0], &paths[1]], 1, &needles);
}

#[test]
fn a_cause_is_printed_once() {
    let args = [
        "eval",
        "--benchmark",
        "3dmatch",
        "--root",
        "/nonexistent-root",
    ];
    let out = run_expect(&args, 2, &[]);
    let err = stderr(&out);
    assert_eq!(err.matches("No such file or directory").count(), 1, "{err}");
}

#[test]
fn top_level_help_lists_only_user_commands() {
    let help = stdout(&run_ok(&["--help"]));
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
    let help = |cmd: &str| stdout(&run_ok(&[cmd, "--help"]));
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
        run_expect(args, 2, &["possible values:"]);
    }
}

#[test]
fn register_samples_subsets_fpfh_correspondences() {
    let (s, t) = pair();
    let register = |extra: &[&str]| {
        let base = ["register", &s, &t, "--ransac-iters", "2000"];
        run_json(&[&base[..], extra, &["--json"]].concat())
    };
    let all = register(&[]);
    let some = register(&["--samples", "200"]);
    assert!(all["num_correspondences"].as_u64().unwrap() > 200, "{all}");
    assert_eq!(some["num_correspondences"], 200, "{some}");
    let again = register(&["--samples", "200"]);
    assert_eq!(
        again["T_target_source"], some["T_target_source"],
        "seeded: same subset, same pose"
    );
}

fn launch_cmd(out: &Path, extra: &[&str]) -> Command {
    let extra = [&["--ransac-iters", "2000"][..], extra].concat();
    command(&launch_args(&real(PAIR), out, &extra))
}

#[test]
fn launch_refuses_to_overwrite_results_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let first = launch_cmd(&out, &[]).output().unwrap();
    assert_exit(&first, 0);
    let before = std::fs::read_to_string(out.join("results.jsonl")).unwrap();
    let again = launch_cmd(&out, &[]).output().unwrap();
    assert_exit(&again, 2);
    assert_stderr_has(&again, &["--force"]);
    assert_eq!(
        std::fs::read_to_string(out.join("results.jsonl")).unwrap(),
        before,
        "results untouched"
    );
    let forced = launch_cmd(&out, &["--force"]).output().unwrap();
    assert_exit(&forced, 0);
    assert_eq!(result_lines(&out), 1);
    // --samples is the learned pipeline's; with FPFH it is an error, not ignored.
    let samples = launch_cmd(&dir.path().join("s"), &["--samples", "250"])
        .output()
        .unwrap();
    assert_exit(&samples, 2);
    assert_stderr_has(&samples, &["--method learned"]);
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
    assert_exit(&plain, 0);
    assert_stderr_has(&plain, &["INFO", "1 pairs"]);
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
    assert_exit(&quiet, 0);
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
        assert_exit(&verbose, 0);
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
    assert_exit(&status, 0);
    let screen = String::from_utf8_lossy(&std::fs::read(&typescript).unwrap()).into_owned();
    assert!(
        screen.contains("/1 pairs"),
        "no bar on the terminal:\n{screen}"
    );
    assert_eq!(result_lines(&out), 1);
}

#[test]
fn synth_config_is_toml_and_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let text = stdout(&run_ok(&[
        "synth",
        "indoor",
        "--print-config",
        "--scenes",
        "3",
    ]));
    assert!(text.contains("scenes = 3"), "{text}");
    let file = dir.path().join("indoor.toml");
    std::fs::write(&file, &text).unwrap();
    let again = run_ok(&[
        "synth",
        "indoor",
        "--print-config",
        "--config",
        file.to_str().unwrap(),
        "--scenes",
        "3",
    ]);
    assert_eq!(
        stdout(&again),
        text,
        "the printed TOML reads back to the same configuration"
    );
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "scenes = \"many\"\n").unwrap();
    let bad_arg = bad.to_str().unwrap();
    let args = ["synth", "indoor", "--print-config", "--config", bad_arg];
    run_expect(&args, 2, &["bad.toml"]);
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

/// `d3former ARGS` with `TMPDIR=tmp`, where the demo makes its temporary folder.
fn demo(tmp: &Path, args: &[&str]) -> Output {
    command(args).env("TMPDIR", tmp).output().unwrap()
}

#[test]
fn demo_removes_its_temp_folder_and_keeps_an_out_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let out = demo(tmp.path(), &["demo", "--ransac-iters", "5000"]);
    assert_exit(&out, 0);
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
    let out = demo(tmp.path(), &args);
    assert_exit(&out, 0);
    assert!(kept.join("results.jsonl").is_file() && kept.join("pair/source.npy").is_file());
    let again = demo(tmp.path(), &args);
    assert_eq!(
        again.status.code(),
        Some(2),
        "a second demo into the same --out needs --force"
    );
}
