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

/// The features of every dependency of `d3former` (the package alone, as `cargo install`
/// resolves it) and of `d3former-python` (alone, as maturin's `pip install .` builds it)
/// against the same dependency in the workspace build: equal sets, so that both reuse what
/// `cargo build --workspace` compiled instead of rebuilding candle and every crate of ours
/// (launch/cli/Cargo.toml and python/Cargo.toml say what they list for it).
#[test]
fn the_packages_built_alone_resolve_the_features_of_the_workspace_build() {
    use std::collections::{BTreeMap, BTreeSet};
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let features = |select: &[&str]| -> BTreeMap<String, BTreeSet<String>> {
        let out = Command::new(&cargo)
            .arg("tree")
            .args(select)
            .args([
                "--offline",
                "--locked",
                "-e",
                "normal,build",
                "--prefix",
                "none",
            ])
            .args(["-f", "{p}|{f}"])
            .current_dir(root)
            .output()
            .expect("run cargo tree");
        assert!(out.status.success(), "cargo tree failed:\n{}", stderr(&out));
        let mut map = BTreeMap::<String, BTreeSet<String>>::new();
        for line in stdout(&out).lines() {
            let Some((package, list)) = line.split_once('|') else {
                continue;
            };
            // "name v1.2.3 (path)" -> "name v1.2.3"; "(*)" marks a repeated subtree.
            let id: String = package
                .split_whitespace()
                .take(2)
                .collect::<Vec<_>>()
                .join(" ");
            let list = list.trim_end_matches(" (*)");
            map.entry(id)
                .or_default()
                .extend(list.split(',').filter(|f| !f.is_empty()).map(str::to_owned));
        }
        map
    };
    let workspace = features(&["--workspace"]);
    for package in ["d3former", "d3former-python"] {
        let alone = features(&["-p", package]);
        assert!(alone.len() > 100, "{package}: {} packages", alone.len());
        let differ: Vec<String> = alone
            .iter()
            .filter_map(|(id, f)| {
                let w = workspace.get(id)?;
                let more: Vec<_> = w.difference(f).collect();
                (w != f).then(|| format!("{id}: workspace adds {more:?}"))
            })
            .collect();
        assert!(differ.is_empty(), "{package} alone:\n{}", differ.join("\n"));
    }
}
