//! `register --method learned` end to end with seeded random weights of each preset
//! (written by `d3former weights init`): correspondences and a pose through every
//! estimator, deterministic, and the same with and without `--gt`.

mod support;

use std::path::{Path, PathBuf};

use support::{
    assert_exit, assert_stderr_has, json, lidar_pair_args, real_pair_args, run, run_json, stderr,
    weights_init,
};

fn init_weights(dir: &Path, preset: &str) -> String {
    let file = dir.join(format!("{preset}.safetensors"));
    weights_init(&file, preset, "3");
    file.to_str().unwrap().to_string()
}

/// The real 3DMatch pair: source, target, ground truth.
fn threedmatch() -> [PathBuf; 3] {
    real_pair_args().map(PathBuf::from)
}

/// The real LiDAR pair: source, target, ground truth.
fn lidar() -> [PathBuf; 3] {
    lidar_pair_args().map(PathBuf::from)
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

fn check_preset(preset: &str, [src, tgt, gt]: &[PathBuf; 3], estimators: &[&str]) {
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
    check_preset("indoor-small", &threedmatch(), &["svd", "lgr", "ransac"]);
}

#[test]
fn threedmatch_random_weights() {
    check_preset("3dmatch", &threedmatch(), &["lgr"]);
}

#[test]
fn outdoor_presets_random_weights_on_the_lidar_pair() {
    for preset in ["outdoor-small", "kitti"] {
        check_preset(preset, &lidar(), &["lgr", "ransac"]);
    }
}

/// `register SOURCE TARGET --method learned EXTRA..` on the real 3DMatch pair.
fn learned_on_real_3dmatch_pair(extra: &[&str]) -> std::process::Output {
    let [src, tgt, _] = real_pair_args();
    let mut args = vec!["register", &src, &tgt, "--method", "learned"];
    args.extend_from_slice(extra);
    run(&args)
}

#[test]
fn a_model_of_the_wrong_preset_is_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let model = init_weights(dir.path(), "indoor-small");
    let out = learned_on_real_3dmatch_pair(&["--model", &model, "--preset", "outdoor-small"]);
    assert_exit(&out, 2);
    // The error names the file.
    assert_stderr_has(&out, &[&model]);
}

/// The shipped model is embedded: `--method learned` needs no `--model`.
#[test]
fn the_embedded_indoor_model_runs_without_model_flag() {
    let out = learned_on_real_3dmatch_pair(&["--estimator", "lgr", "--json"]);
    assert_exit(&out, 0);
    let v = json(&out);
    assert_eq!(v["method"], "learned");
    assert!(v["num_correspondences"].as_u64().unwrap() >= 3, "{v}");
}

/// The shipped outdoor model (`outdoor-small-cyl`, the default) registers the real LiDAR
/// pair (KITTI criterion: RRE < 5 deg, RTE < 2 m; measured RRE 1.24 / 0.14 deg) with both
/// LGR and RANSAC, with no `--model`.
#[test]
fn the_embedded_outdoor_model_registers_the_lidar_pair() {
    let [src, tgt, gt] = lidar_pair_args();
    for estimator in ["lgr", "ransac"] {
        let v = run_json(&[
            "register",
            &src,
            &tgt,
            "--method",
            "learned",
            "--estimator",
            estimator,
            "--gt",
            &gt,
            "--json",
        ]);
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
    let [_, _, gt] = real_pair_args();
    let out = learned_on_real_3dmatch_pair(&["--estimator", "ransac", "--gt", &gt, "--json"]);
    assert_exit(&out, 0);
    let v = json(&out);
    let (rre, rte) = (v["rre_deg"].as_f64().unwrap(), v["rte_m"].as_f64().unwrap());
    assert!(rre < 5.0 && rte < 0.2, "RRE {rre} deg, RTE {rte} m");
}
