//! Rotation robustness end to end on the real 3DMatch pair: `bench rotation` (the fixed
//! SO(3) sweep) and `eval --rotate-source` (the RotatedMatch protocol).

mod support;

use support::{assemble_real_benchmark, eval_json, real_pair_args, run_expect, run_json};

/// The sweep's rows for one method, as JSON.
fn sweep(method: &str) -> Vec<serde_json::Value> {
    sweep_with(&["--methods", method])
}

/// `bench rotation` on the real pair with `args`, its rows as JSON.
fn sweep_with(args: &[&str]) -> Vec<serde_json::Value> {
    sweep_on(real_pair_args(), args)
}

/// `bench rotation SOURCE TARGET --gt T` with `args`, its rows as JSON.
fn sweep_on([src, tgt, gt]: [String; 3], args: &[&str]) -> Vec<serde_json::Value> {
    let mut all = vec!["bench", "rotation", &src, &tgt, "--gt", &gt, "--json", "-"];
    all.extend_from_slice(args);
    run_json(&all).as_array().cloned().unwrap_or_default()
}

/// `rows` are `n` rows and none of them registered (`who` names the model in the message).
fn none_registered(rows: &[serde_json::Value], n: usize, who: &str) {
    assert_eq!(rows.len(), n, "{who}: {rows:?}");
    for r in rows {
        assert_eq!(r["registered"], false, "{who}: {r}");
    }
}

/// The test-time rotation search (`--rotations 48`) lets the embedded `indoor-small`, which
/// is not rotation invariant and was trained on scans turned mostly about the vertical,
/// register the real pair tilted by 90 deg, turned half a turn about the vertical (the
/// image's `y`) and 90 deg about an oblique axis; the model alone registers none of the
/// three (issue 12's sweep). Named with `--preset`: the default indoor model is invariant.
#[test]
fn the_rotation_search_registers_the_learned_model_under_tilts_and_a_half_turn() {
    let only = [
        "--methods",
        "learned",
        "--preset",
        "indoor-small",
        "--only",
        "x 90;y 180;(0,1,-1) 90",
    ];
    let plain = sweep_with(&only);
    let searched = sweep_with(&[&only[..], &["--rotations", "48"]].concat());
    assert_eq!((plain.len(), searched.len()), (3, 3));
    for (p, s) in plain.iter().zip(&searched) {
        assert_eq!(p["rotation"], s["rotation"]);
        assert_eq!(p["registered"], false, "registered without the search: {p}");
        assert_eq!(s["registered"], true, "not registered with the search: {s}");
    }
}

#[test]
fn only_names_rotations_of_the_sweep() {
    let [src, tgt, gt] = real_pair_args();
    let args = [
        "bench",
        "rotation",
        &src,
        &tgt,
        "--gt",
        &gt,
        "--methods",
        "fpfh",
        "--only",
        "x 91",
    ];
    run_expect(&args, 2, &["no rotation \"x 91\"", "x 90"]);
}

/// FPFH no longer depends on the clouds' frame: every turn of the source (yaw about the
/// image vertical `y`, tilts about `x`, oblique axes; up to 180 deg) registers by the
/// benchmark's RMSE rule. Before the normals were oriented locally it failed 7 of 25
/// (`y 90`, `y 180`, `x 180`, ...).
#[test]
fn fpfh_registers_the_real_pair_under_every_rotation_of_the_sweep() {
    let rows = sweep("fpfh");
    assert_eq!(rows.len(), 25);
    for label in ["y 90", "y 180", "x 90", "x 180"] {
        assert!(
            rows.iter().any(|r| r["rotation"] == label),
            "{label} missing from the sweep"
        );
    }
    let failed: Vec<String> = rows
        .iter()
        .filter(|r| r["registered"] != true)
        .map(|r| format!("{} (RRE {})", r["rotation"], r["rre_deg"]))
        .collect();
    assert!(failed.is_empty(), "not registered: {failed:?}");
}

/// RotatedMatch: the same seed gives the same bits, another seed another turn; the turned
/// pair still registers (FPFH is frame-independent) under the turned ground truth.
#[test]
fn rotate_source_is_seeded_and_registers_under_the_turned_gt() {
    let dir = tempfile::tempdir().unwrap();
    assemble_real_benchmark(dir.path());
    let eval = |seed: &str| eval_json(dir.path(), "fpfh", &["--rotate-source", seed]);
    let (a, b, c) = (eval("7"), eval("7"), eval("8"));
    assert_eq!(a["rotate_source"], 7);
    let rec = |v: &serde_json::Value, k: &str| v["per_pair"][0][k].clone();
    for k in ["rmse2", "rre_deg", "rte_m", "ir", "correspondences"] {
        assert_eq!(
            rec(&a, k),
            rec(&b, k),
            "{k} differs between two runs with the same seed"
        );
    }
    assert_ne!(
        rec(&a, "ir"),
        rec(&c, "ir"),
        "seeds 7 and 8 gave the same turn"
    );
    assert_eq!(a["registered"], 1, "{a}");
    assert!(rec(&a, "rmse2").as_f64().unwrap() < 0.04, "{a}");
}

/// `--rotate-tilt-max`: LiDAR-like turns (uniform yaw about z, tilt <= DEG) instead of
/// SO(3), seeded like them, reported in the summary, registered under the turned GT; the
/// bound needs `--rotate-source` and degrees in [0, 180] (exit 2 otherwise).
#[test]
fn rotate_tilt_max_turns_the_source_about_the_vertical() {
    let dir = tempfile::tempdir().unwrap();
    assemble_real_benchmark(dir.path());
    let root = dir.path().to_str().unwrap();
    let lidar = |seed: &str| {
        eval_json(
            dir.path(),
            "fpfh",
            &["--rotate-source", seed, "--rotate-tilt-max", "5"],
        )
    };
    let (a, b) = (lidar("7"), lidar("7"));
    let so3 = eval_json(dir.path(), "fpfh", &["--rotate-source", "7"]);
    assert_eq!(
        (a["rotate_source"].clone(), a["rotate_tilt_max_deg"].clone()),
        (7.into(), 5.0.into())
    );
    assert!(so3.get("rotate_tilt_max_deg").is_none(), "{so3}");
    let rec = |v: &serde_json::Value, k: &str| v["per_pair"][0][k].clone();
    assert_eq!(rec(&a, "ir"), rec(&b, "ir"));
    assert_ne!(
        rec(&a, "ir"),
        rec(&so3, "ir"),
        "the LiDAR turn equals the SO(3) one"
    );
    assert_eq!(a["registered"], 1, "{a}");
    let base = [
        "eval",
        "--benchmark",
        "3dmatch",
        "--root",
        root,
        "--method",
        "fpfh",
    ];
    let alone = [&base[..], &["--rotate-tilt-max", "5"]].concat();
    run_expect(&alone, 2, &["--rotate-source"]);
    let wide = [
        &base[..],
        &["--rotate-source", "1", "--rotate-tilt-max", "200"],
    ]
    .concat();
    run_expect(&wide, 2, &["outside [0, 180]"]);
}

/// The shipped rotation-invariant model (`models/indoor-small-cyl`, embedded; the indoor
/// default of `--method learned`, so no `--preset` here) registers the real pair upright
/// and under at least 6 turns of the sweep about horizontal or oblique axes (issue 12's
/// criterion), without a rotation search, and at least 23 of the 25 turns (the model
/// shipped since 2026-12-24's roughness run registers all 25; the margin is for float
/// rounding of later kernels at a RANSAC draw's edge); the shipped `indoor-small`, trained
/// upright, fails the two tilts `x 135` and `x 180`. The image's vertical is `y`, so a tilt
/// is a turn about any other axis. (The whole sweep, not a list of turns: each snapshot of
/// the run registers a different subset.)
#[test]
fn the_embedded_invariant_model_registers_the_real_pair_upright_and_tilted() {
    let rows = sweep("learned");
    assert_eq!(rows.len(), 25, "{rows:?}");
    let registered: Vec<&serde_json::Value> =
        rows.iter().filter(|r| r["registered"] == true).collect();
    let label = |r: &serde_json::Value| r["rotation"].as_str().unwrap_or("").to_string();
    let names: Vec<String> = registered.iter().map(|r| label(r)).collect();
    assert!(
        names.iter().any(|n| n == "identity"),
        "upright not registered: {rows:?}"
    );
    let tilted = registered
        .iter()
        .filter(|r| r["axis"][0] != 0.0 || r["axis"][2] != 0.0)
        .count();
    assert!(tilted >= 6, "{tilted} tilted turns registered: {names:?}");
    assert!(
        names.len() >= 23,
        "{} of 25 registered: {names:?}",
        names.len()
    );
    let upright_model = sweep_with(&[
        "--methods",
        "learned",
        "--preset",
        "indoor-small",
        "--only",
        "x 135;x 180",
    ]);
    none_registered(&upright_model, 2, "indoor-small");
}

/// The shipped outdoor model of `--method learned` (`models/outdoor-small-cyl`, embedded;
/// rotation invariant like the indoor one) registers the real LiDAR pair upright and under
/// at least 23 of the 25 turns of the sweep by the KITTI rule (RRE < 5 deg, RTE < 2 m), and
/// within 3 deg / 0.5 m at every turn it registers; `outdoor-small`, trained upright,
/// registers none of the three turns named here (it fails from `z 45` on).
#[test]
fn the_embedded_outdoor_model_registers_the_lidar_pair_under_the_sweep() {
    let rows = sweep_on(support::lidar_pair_args(), &["--methods", "learned"]);
    assert_eq!(rows.len(), 25, "{rows:?}");
    let registered: Vec<&serde_json::Value> =
        rows.iter().filter(|r| r["registered"] == true).collect();
    assert!(
        registered.iter().any(|r| r["rotation"] == "identity"),
        "upright not registered: {rows:?}"
    );
    assert!(
        registered.len() >= 23,
        "{} of 25: {rows:?}",
        registered.len()
    );
    for r in &registered {
        let (rre, rte) = (r["rre_deg"].as_f64().unwrap(), r["rte_m"].as_f64().unwrap());
        assert!(rre < 3.0 && rte < 0.5, "{r}");
    }
    let upright_model = sweep_on(
        support::lidar_pair_args(),
        &[
            "--methods",
            "learned",
            "--preset",
            "outdoor-small",
            "--only",
            "z 90;x 90;(1,1,1) 135",
        ],
    );
    none_registered(&upright_model, 3, "outdoor-small");
}
