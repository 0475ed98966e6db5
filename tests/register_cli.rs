//! `d3former register` end to end: the built binary on real scans and on broken files.

mod support;

use std::process::Output;

use support::{
    assert_exit, assert_stderr_has, json, lidar_pair_args, real_pair_args, run, run_json, stdout,
};

/// `register SOURCE TARGET --method fpfh EXTRA..`.
fn fpfh(source: &str, target: &str, extra: &[&str]) -> Output {
    let mut args = vec!["register", source, target, "--method", "fpfh"];
    args.extend_from_slice(extra);
    run(&args)
}

/// The registration error of `v` (`--gt` given) is within `rre_deg` and `rte_m`.
fn assert_registered(v: &serde_json::Value, rre_deg: f64, rte_m: f64) {
    let (rre, rte) = (v["rre_deg"].as_f64().unwrap(), v["rte_m"].as_f64().unwrap());
    assert!(
        rre < rre_deg && rte < rte_m,
        "not registered: rre {rre} deg, rte {rte} m"
    );
}

#[test]
fn fpfh_registers_the_real_3dmatch_pair() {
    let [s, t, g] = real_pair_args();
    let v = run_json(&["register", &s, &t, "--method", "fpfh", "--gt", &g, "--json"]);
    assert_registered(&v, 5.0, 0.2);
    assert_eq!(v["method"], "fpfh");
    assert_eq!(v["estimator"], "ransac");
    assert!(v["num_correspondences"].as_u64().unwrap() >= 3);
    assert!(v["inliers"].as_u64().unwrap() >= 3);
    let rows = v["T_target_source"].as_array().unwrap();
    assert_eq!(rows.len(), 4);
    assert_eq!(rows[3], serde_json::json!([0.0, 0.0, 0.0, 1.0]));
    for key in ["load", "pose", "total"] {
        assert!(
            v["timings_ms"][key].as_f64().is_some(),
            "timings_ms.{key} missing: {v}"
        );
    }
}

#[test]
fn fpfh_registers_the_real_lidar_pair() {
    let [s, t, g] = lidar_pair_args();
    let out = fpfh(&s, &t, &["--voxel-size", "0.3", "--gt", &g, "--json"]);
    assert_exit(&out, 0);
    let v = json(&out);
    assert_eq!(v["scene"], "outdoor");
    assert_registered(&v, 5.0, 2.0);
}

#[test]
fn output_is_deterministic_and_independent_of_gt() {
    let [s, t, g] = real_pair_args();
    let iters = ["--ransac-iters", "5000"];
    let plain_a = fpfh(&s, &t, &iters);
    let plain_b = fpfh(&s, &t, &iters);
    let with_gt = fpfh(&s, &t, &[&iters[..], &["--gt", &g]].concat());
    assert_exit(&plain_a, 0);
    assert_eq!(stdout(&plain_a), stdout(&plain_b), "two runs differ");
    assert_eq!(
        stdout(&plain_a),
        stdout(&with_gt),
        "--gt changed the estimate"
    );
    let text = stdout(&plain_a);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 4, "expected 4 matrix lines:\n{text}");
    assert!(lines.iter().all(|l| l.split_whitespace().count() == 4));
}

#[test]
fn out_aligned_writes_a_readable_ply() {
    let [s, t, _] = real_pair_args();
    let dir = tempfile::tempdir().unwrap();
    let ply = dir.path().join("aligned.ply");
    let out = fpfh(
        &s,
        &t,
        &[
            "--ransac-iters",
            "2000",
            "--out-aligned",
            ply.to_str().unwrap(),
        ],
    );
    assert_exit(&out, 0);
    let cloud = d3former_common::io::read_cloud(&ply).unwrap();
    assert_eq!(cloud.len(), 15_953 + 18_977);
}

#[test]
fn bad_input_exits_2_and_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let [s, _, _] = real_pair_args();
    let truncated = dir.path().join("truncated.npy");
    let bytes = std::fs::read(&s).unwrap();
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let missing = dir.path().join("missing.ply");
    let unknown = dir.path().join("cloud.obj");
    std::fs::write(&unknown, "v 0 0 0\n").unwrap();
    for bad in [&truncated, &missing, &unknown] {
        let out = run(&["register", bad.to_str().unwrap(), &s]);
        assert_exit(&out, 2);
        // The error names the file.
        assert_stderr_has(&out, &[bad.file_name().unwrap().to_str().unwrap()]);
    }
    assert_exit(&run(&["register", &s]), 2);
    let bad_gt = run(&["register", &s, &s, "--gt", unknown.to_str().unwrap()]);
    assert_exit(&bad_gt, 2);
}

#[test]
fn unregistrable_input_exits_1_with_a_reason() {
    // Two valid clouds with no structure to match: a handful of isolated points.
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.ply");
    let b = dir.path().join("b.ply");
    let sparse = |offset: f32| {
        d3former_common::PointCloud::new(
            (0..5)
                .map(|i| [i as f32 * 3.0 + offset, 0.0, 0.0])
                .collect(),
        )
    };
    d3former_common::io::write_ply(&a, &sparse(0.0)).unwrap();
    d3former_common::io::write_ply(&b, &sparse(0.5)).unwrap();
    let out = fpfh(a.to_str().unwrap(), b.to_str().unwrap(), &[]);
    assert_exit(&out, 1);
    assert_stderr_has(&out, &["registration failed"]);
}

/// `fitness` / `inlier_rmse_m` (Open3D's `evaluate_registration` at `fitness_threshold_m`)
/// against a brute-force nearest-neighbour search over the whole clouds, in f64, here.
#[test]
fn fitness_and_inlier_rmse_match_a_brute_force_evaluation() {
    let [s, t, _] = real_pair_args();
    let out = fpfh(&s, &t, &["--ransac-iters", "5000", "--json"]);
    assert_exit(&out, 0);
    let v = json(&out);
    let thr = v["fitness_threshold_m"]
        .as_f64()
        .expect("fitness_threshold_m");
    assert_eq!(thr, 0.05, "indoor threshold: the RANSAC inlier threshold");
    let rows = v["T_target_source"].as_array().unwrap();
    let m: Vec<Vec<f64>> = rows
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect();
    let src = d3former_common::io::read_npy_cloud(std::path::Path::new(&s)).unwrap();
    let tgt = d3former_common::io::read_npy_cloud(std::path::Path::new(&t)).unwrap();
    let (mut count, mut sum2) = (0usize, 0.0f64);
    for p in &src.points {
        let q: Vec<f64> = (0..3)
            .map(|i| {
                m[i][0] * p[0] as f64 + m[i][1] * p[1] as f64 + m[i][2] * p[2] as f64 + m[i][3]
            })
            .collect();
        let best = tgt
            .points
            .iter()
            .map(|r| (0..3).map(|i| (q[i] - r[i] as f64).powi(2)).sum::<f64>())
            .fold(f64::INFINITY, f64::min);
        if best < thr * thr {
            count += 1;
            sum2 += best;
        }
    }
    let fitness = count as f64 / src.len() as f64;
    let rmse = (sum2 / count as f64).sqrt();
    let (got_f, got_r) = (
        v["fitness"].as_f64().unwrap(),
        v["inlier_rmse_m"].as_f64().unwrap(),
    );
    // f32 vs f64 arithmetic may flip a point on the threshold; a few in 32k at most.
    assert!(
        (got_f - fitness).abs() < 1e-3,
        "fitness {got_f} vs brute force {fitness}"
    );
    assert!(
        (got_r - rmse).abs() < 1e-4,
        "inlier_rmse_m {got_r} vs brute force {rmse}"
    );
    assert!(
        fitness > 0.3,
        "a registered 3DMatch pair overlaps: fitness {fitness}"
    );
    assert_eq!(v["correspondences"], v["num_correspondences"]);
    assert!(v["correspondence_inlier_rmse_m"].as_f64().is_some());
}
