//! `register --method learned` end to end with seeded random weights of each preset
//! (written by `d3former weights init`): correspondences and a pose through every
//! estimator, deterministic, and the same with and without `--gt`.

mod support;

use std::path::Path;

use support::{json, real, run, stderr};

fn init_weights(dir: &Path, preset: &str) -> String {
    let file = dir.join(format!("{preset}.safetensors"));
    let out = run(&[
        "weights",
        "init",
        "--preset",
        preset,
        "--seed",
        "3",
        "--out",
        file.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "weights init {preset}: {}",
        stderr(&out)
    );
    file.to_str().unwrap().to_string()
}

fn register(
    pair: (&Path, &Path),
    preset: &str,
    model: &str,
    estimator: &str,
    extra: &[&str],
) -> serde_json::Value {
    let mut args = vec![
        "register",
        pair.0.to_str().unwrap(),
        pair.1.to_str().unwrap(),
        "--method",
        "learned",
        "--model",
        model,
        "--preset",
        preset,
        "--estimator",
        estimator,
        "--ransac-iters",
        "5000",
        "--json",
    ];
    args.extend_from_slice(extra);
    let out = run(&args);
    // Random weights may give a pose RANSAC cannot confirm: exit 1 is allowed, with a reason.
    match out.status.code() {
        Some(0) => json(&out),
        Some(1) => {
            assert!(!stderr(&out).trim().is_empty(), "exit 1 without a reason");
            serde_json::json!({ "failed": stderr(&out) })
        }
        other => panic!("{preset}/{estimator}: exit {other:?}: {}", stderr(&out)),
    }
}

fn check_preset(preset: &str, src: &Path, tgt: &Path, gt: &Path, estimators: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let model = init_weights(dir.path(), preset);
    for &e in estimators {
        let a = register((src, tgt), preset, &model, e, &[]);
        if a.get("failed").is_none() {
            assert_eq!(a["method"], "learned");
            assert!(
                a["num_correspondences"].as_u64().unwrap() >= 3,
                "{preset}/{e}: {a}"
            );
            let t = a["T_target_source"].as_array().unwrap();
            assert_eq!(t.len(), 4);
            assert!(
                t.iter()
                    .flat_map(|r| r.as_array().unwrap())
                    .all(|x| x.as_f64().is_some_and(f64::is_finite)),
                "{a}"
            );
        }
        // Deterministic, and the ground truth is only read for the error numbers.
        let b = register(
            (src, tgt),
            preset,
            &model,
            e,
            &["--gt", gt.to_str().unwrap()],
        );
        if a.get("failed").is_some() {
            assert!(
                b.get("failed").is_some(),
                "{preset}/{e}: failed without --gt but not with it"
            );
            continue;
        }
        assert_eq!(
            a["T_target_source"], b["T_target_source"],
            "{preset}/{e}: output changed with --gt"
        );
        assert_eq!(a["num_correspondences"], b["num_correspondences"]);
        assert!(b["rre_deg"].as_f64().is_some(), "{b}");
    }
}

#[test]
fn indoor_small_random_weights_every_estimator() {
    let r = real("3dmatch-redkitchen-0-6");
    check_preset(
        "indoor-small",
        &r.join("source_cloud_bin_6.npy"),
        &r.join("target_cloud_bin_0.npy"),
        &r.join("T_target_source.txt"),
        &["svd", "lgr", "ransac"],
    );
}

#[test]
fn threedmatch_random_weights() {
    let r = real("3dmatch-redkitchen-0-6");
    check_preset(
        "3dmatch",
        &r.join("source_cloud_bin_6.npy"),
        &r.join("target_cloud_bin_0.npy"),
        &r.join("T_target_source.txt"),
        &["lgr"],
    );
}

#[test]
fn outdoor_presets_random_weights_on_the_lidar_pair() {
    let r = real("lidar-urban-pair");
    for preset in ["outdoor-small", "kitti"] {
        check_preset(
            preset,
            &r.join("source.pcd"),
            &r.join("target.pcd"),
            &r.join("T_target_source.txt"),
            &["lgr", "ransac"],
        );
    }
}

/// `register SOURCE TARGET --method learned EXTRA..` on the real 3DMatch pair.
fn learned_on_real_3dmatch_pair(extra: &[&str]) -> std::process::Output {
    let r = real("3dmatch-redkitchen-0-6");
    let (src, tgt) = (
        r.join("source_cloud_bin_6.npy"),
        r.join("target_cloud_bin_0.npy"),
    );
    let mut args = vec![
        "register",
        src.to_str().unwrap(),
        tgt.to_str().unwrap(),
        "--method",
        "learned",
    ];
    args.extend_from_slice(extra);
    run(&args)
}

#[test]
fn a_model_of_the_wrong_preset_is_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let model = init_weights(dir.path(), "indoor-small");
    let out = learned_on_real_3dmatch_pair(&["--model", &model, "--preset", "outdoor-small"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains(&model),
        "the error names the file: {}",
        stderr(&out)
    );
}

/// The shipped model is embedded: `--method learned` needs no `--model`.
#[test]
fn the_embedded_indoor_model_runs_without_model_flag() {
    let out = learned_on_real_3dmatch_pair(&["--estimator", "lgr", "--json"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let v = json(&out);
    assert_eq!(v["method"], "learned");
    assert!(v["num_correspondences"].as_u64().unwrap() >= 3, "{v}");
}

/// The shipped outdoor model registers the real LiDAR pair (KITTI criterion: RRE < 5 deg,
/// RTE < 2 m; measured RRE ~0.2 deg) with both LGR and RANSAC, with no `--model`.
#[test]
fn the_embedded_outdoor_model_registers_the_lidar_pair() {
    let r = real("lidar-urban-pair");
    let (src, tgt, gt) = (
        r.join("source.pcd"),
        r.join("target.pcd"),
        r.join("T_target_source.txt"),
    );
    for estimator in ["lgr", "ransac"] {
        let out = run(&[
            "register",
            src.to_str().unwrap(),
            tgt.to_str().unwrap(),
            "--method",
            "learned",
            "--estimator",
            estimator,
            "--gt",
            gt.to_str().unwrap(),
            "--json",
        ]);
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
        let v = json(&out);
        assert_eq!(v["scene"], "outdoor", "{v}");
        let (rre, rte) = (v["rre_deg"].as_f64().unwrap(), v["rte_m"].as_f64().unwrap());
        assert!(
            rre < 5.0 && rte < 2.0,
            "{estimator}: RRE {rre} deg, RTE {rte} m"
        );
    }
}

/// The shipped indoor model registers the real 3DMatch pair with RANSAC (RTE < 0.2 m).
#[test]
fn the_embedded_indoor_model_registers_the_3dmatch_pair_with_ransac() {
    let r = real("3dmatch-redkitchen-0-6");
    let gt = r.join("T_target_source.txt");
    let out = learned_on_real_3dmatch_pair(&[
        "--estimator",
        "ransac",
        "--gt",
        gt.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let v = json(&out);
    let (rre, rte) = (v["rre_deg"].as_f64().unwrap(), v["rte_m"].as_f64().unwrap());
    assert!(rre < 5.0 && rte < 0.2, "RRE {rre} deg, RTE {rte} m");
}
