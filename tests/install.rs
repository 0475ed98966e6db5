//! `cargo install --path launch/cli` (the README's install command) gives a binary that runs
//! `demo` and `launch` from wherever it is installed: the stage processes re-exec the
//! running binary itself (`/proc/self/exe`), not `target/release/d3former`.
//!
//! The install reuses this workspace's `target/` (`--target-dir`), so it compiles nothing
//! that `cargo build --release --workspace --bins` already built.

mod support;

use std::path::Path;
use std::process::Command;

use support::{real, stderr, stdout};

#[test]
fn the_installed_binary_runs_demo_and_launch_from_elsewhere() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let prefix = tempfile::tempdir().unwrap();
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let install = Command::new(cargo)
        .args([
            "install",
            "--path",
            "launch/cli",
            "--locked",
            "--offline",
            "--quiet",
            "--root",
        ])
        .arg(prefix.path())
        .arg("--target-dir")
        .arg(root.join("target"))
        .current_dir(root)
        .output()
        .expect("run cargo install");
    assert!(
        install.status.success(),
        "cargo install failed:\n{}",
        stderr(&install)
    );
    let bin = prefix.path().join("bin").join("d3former");
    assert!(bin.is_file(), "{} was not installed", bin.display());

    // Run from an unrelated folder, with target/ out of reach of PATH.
    let elsewhere = tempfile::tempdir().unwrap();
    let demo = Command::new(&bin)
        .args(["demo", "--ransac-iters", "5000"])
        .current_dir(elsewhere.path())
        .env("PATH", "/usr/bin:/bin")
        .output()
        .unwrap();
    assert!(
        demo.status.success(),
        "installed demo failed:\n{}",
        stderr(&demo)
    );
    assert!(
        stdout(&demo).contains("pose error: RRE"),
        "{}",
        stdout(&demo)
    );

    let out = elsewhere.path().join("out");
    let launch = Command::new(&bin)
        .args(["launch", "--ransac-iters", "2000", "--input"])
        .arg(real("3dmatch-redkitchen-0-6"))
        .arg("--output")
        .arg(&out)
        .current_dir(elsewhere.path())
        .env("PATH", "/usr/bin:/bin")
        .output()
        .unwrap();
    assert!(
        launch.status.success(),
        "installed launch failed:\n{}",
        stderr(&launch)
    );
    let results = std::fs::read_to_string(out.join("results.jsonl")).unwrap();
    let line: serde_json::Value = serde_json::from_str(results.lines().next().unwrap()).unwrap();
    assert!(
        line.get("error").is_none() && line["T_target_source"].is_array(),
        "{line}"
    );
}
