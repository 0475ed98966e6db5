//! `d3former register` end to end: the built binary on real scans and on broken files.

mod support;

use support::{json, real, run, stderr, stdout};

const PAIR: &str = "3dmatch-redkitchen-0-6";

fn pair_paths() -> (String, String, String) {
    let s = real(&format!("{PAIR}/source_cloud_bin_6.npy"));
    let t = real(&format!("{PAIR}/target_cloud_bin_0.npy"));
    let g = real(&format!("{PAIR}/T_target_source.txt"));
    (
        s.display().to_string(),
        t.display().to_string(),
        g.display().to_string(),
    )
}

#[test]
fn fpfh_registers_the_real_3dmatch_pair() {
    let (s, t, g) = pair_paths();
    let out = run(&["register", &s, &t, "--method", "fpfh", "--gt", &g, "--json"]);
    assert!(out.status.success(), "stderr: {}", stderr(&out));
    let v = json(&out);
    let rre = v["rre_deg"].as_f64().unwrap();
    let rte = v["rte_m"].as_f64().unwrap();
    assert!(
        rre < 5.0 && rte < 0.2,
        "not registered: rre {rre} deg, rte {rte} m"
    );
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
    let s = real("lidar-urban-pair/source.pcd").display().to_string();
    let t = real("lidar-urban-pair/target.pcd").display().to_string();
    let g = real("lidar-urban-pair/T_target_source.txt")
        .display()
        .to_string();
    let out = run(&[
        "register",
        &s,
        &t,
        "--method",
        "fpfh",
        "--voxel-size",
        "0.3",
        "--gt",
        &g,
        "--json",
    ]);
    assert!(out.status.success(), "stderr: {}", stderr(&out));
    let v = json(&out);
    assert_eq!(v["scene"], "outdoor");
    let (rre, rte) = (v["rre_deg"].as_f64().unwrap(), v["rte_m"].as_f64().unwrap());
    assert!(
        rre < 5.0 && rte < 2.0,
        "not registered: rre {rre} deg, rte {rte} m"
    );
}

#[test]
fn output_is_deterministic_and_independent_of_gt() {
    let (s, t, g) = pair_paths();
    let plain_a = run(&[
        "register",
        &s,
        &t,
        "--method",
        "fpfh",
        "--ransac-iters",
        "5000",
    ]);
    let plain_b = run(&[
        "register",
        &s,
        &t,
        "--method",
        "fpfh",
        "--ransac-iters",
        "5000",
    ]);
    let with_gt = run(&[
        "register",
        &s,
        &t,
        "--method",
        "fpfh",
        "--ransac-iters",
        "5000",
        "--gt",
        &g,
    ]);
    assert!(plain_a.status.success(), "stderr: {}", stderr(&plain_a));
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
    let (s, t, _) = pair_paths();
    let dir = tempfile::tempdir().unwrap();
    let ply = dir.path().join("aligned.ply");
    let out = run(&[
        "register",
        &s,
        &t,
        "--method",
        "fpfh",
        "--ransac-iters",
        "2000",
        "--out-aligned",
        ply.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "stderr: {}", stderr(&out));
    let cloud = d3former_common::io::read_cloud(&ply).unwrap();
    assert_eq!(cloud.len(), 15_953 + 18_977);
}

#[test]
fn bad_input_exits_2_and_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let (s, _, _) = pair_paths();
    let truncated = dir.path().join("truncated.npy");
    let bytes = std::fs::read(&s).unwrap();
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let missing = dir.path().join("missing.ply");
    let unknown = dir.path().join("cloud.obj");
    std::fs::write(&unknown, "v 0 0 0\n").unwrap();
    for bad in [&truncated, &missing, &unknown] {
        let out = run(&["register", bad.to_str().unwrap(), &s]);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{}: stderr {}",
            bad.display(),
            stderr(&out)
        );
        let name = bad.file_name().unwrap().to_str().unwrap();
        assert!(
            stderr(&out).contains(name),
            "error does not name {name}: {}",
            stderr(&out)
        );
    }
    let usage = run(&["register", &s]);
    assert_eq!(usage.status.code(), Some(2));
    let bad_gt = run(&["register", &s, &s, "--gt", unknown.to_str().unwrap()]);
    assert_eq!(bad_gt.status.code(), Some(2), "stderr {}", stderr(&bad_gt));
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
    let out = run(&[
        "register",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--method",
        "fpfh",
    ]);
    assert_eq!(
        out.status.code(),
        Some(1),
        "stdout {} stderr {}",
        stdout(&out),
        stderr(&out)
    );
    assert!(
        stderr(&out).contains("registration failed"),
        "{}",
        stderr(&out)
    );
}

/// `fitness` / `inlier_rmse_m` (Open3D's `evaluate_registration` at `fitness_threshold_m`)
/// against a brute-force nearest-neighbour search over the whole clouds, in f64, here.
#[test]
fn fitness_and_inlier_rmse_match_a_brute_force_evaluation() {
    let (s, t, _) = pair_paths();
    let out = run(&[
        "register",
        &s,
        &t,
        "--method",
        "fpfh",
        "--ransac-iters",
        "5000",
        "--json",
    ]);
    assert!(out.status.success(), "stderr: {}", stderr(&out));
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
