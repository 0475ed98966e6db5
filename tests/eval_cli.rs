//! `d3former eval` end to end on a 3DMatch-layout folder assembled from the real scans.

mod support;

use support::{
    assemble_real_benchmark as assemble, assert_exit, assert_stderr_has, command, eval_args,
    eval_json, eval_out, json, run_expect,
};

#[test]
fn fpfh_eval_on_the_real_pair_reports_rr_and_per_pair_records() {
    let dir = tempfile::tempdir().unwrap();
    assemble(dir.path());
    let out = eval_out(dir.path(), "fpfh", &[]);
    let v = json(&out);
    assert_eq!(v["benchmark"], "3dmatch");
    assert_eq!(v["pairs"], 1, "{v}");
    assert_eq!(v["registered"], 1, "{v}");
    assert_eq!(v["rr"], 1.0);
    assert_eq!(v["fmr"], 1.0);
    let rec = &v["per_pair"][0];
    assert_eq!(rec["scene"], "7-scenes-redkitchen");
    assert_eq!(
        (rec["target"].as_str(), rec["source"].as_str()),
        (Some("0"), Some("6"))
    );
    assert!(rec["rmse2"].as_f64().unwrap() < 0.04, "{rec}");
    assert!(rec["ir"].as_f64().unwrap() > 0.05, "{rec}");
    // The table goes to stderr, one row per scene plus the mean.
    assert_stderr_has(&out, &["7-scenes-redkitchen"]);
}

#[test]
fn eval_on_a_broken_layout_exits_2() {
    let dir = tempfile::tempdir().unwrap();
    assemble(dir.path());
    let gt = dir
        .path()
        .join("7-scenes-redkitchen-evaluation")
        .join("gt.log");
    let text = std::fs::read_to_string(&gt).unwrap();
    let cut: String = text.lines().take(3).map(|l| format!("{l}\n")).collect();
    std::fs::write(&gt, cut).unwrap();
    let root = dir.path().to_str().unwrap();
    run_expect(
        &["eval", "--benchmark", "3dmatch", "--root", root],
        2,
        &["gt.log"],
    );
}

#[test]
fn fpfh_samples_keep_a_seeded_subset_of_the_correspondences() {
    let dir = tempfile::tempdir().unwrap();
    assemble(dir.path());
    let all = eval_json(dir.path(), "fpfh", &[]);
    let n_all = all["per_pair"][0]["correspondences"].as_u64().unwrap();
    let v = eval_json(dir.path(), "fpfh", &["--samples", "100,250"]);
    let runs = v["runs"].as_array().unwrap();
    assert!(n_all > 250, "{all}");
    for (run, n) in runs.iter().zip([100u64, 250]) {
        assert_eq!(run["samples"], n);
        assert_eq!(run["per_pair"][0]["correspondences"], n, "{run}");
        // No keypoint metrics without the learned saliency.
        assert!(run["pir"].is_null() && run["kr"].is_null(), "{run}");
    }
}

#[test]
fn learned_eval_reports_pir_and_the_repeatability_curve() {
    let dir = tempfile::tempdir().unwrap();
    assemble(dir.path());
    let png = dir.path().join("kr.png");
    let extra = ["--samples", "250,1000", "--kr-plot", png.to_str().unwrap()];
    // Without a font (as on a bare machine) the plot is still written, without text.
    let out = command(&eval_args(dir.path(), "learned", &extra))
        .env("D3FORMER_FONT", "none")
        .output()
        .unwrap();
    assert_stderr_has(&out, &["drawn without text"]);
    assert_exit(&out, 0);
    let v = json(&out);
    for run in v["runs"].as_array().unwrap() {
        let pir = run["pir"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&pir), "{run}");
        assert!(
            run["per_pair"][0]["superpoint_matches"].as_u64().unwrap() > 0,
            "{run}"
        );
        for key in ["saliency", "random"] {
            let curve: Vec<f64> = run["kr"][key]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            assert_eq!(curve.len(), run["kr"]["counts"].as_array().unwrap().len());
            assert!(
                curve.iter().all(|k| (0.0..=1.0).contains(k)),
                "{key}: {curve:?}"
            );
        }
    }
    // The keypoints do not depend on the sample count (per-cloud saliency).
    let runs = v["runs"].as_array().unwrap();
    assert_eq!(runs[0]["kr"], runs[1]["kr"]);
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
}

/// The shipped indoor model registers the real 3DMatch pair by the benchmark's own
/// criterion (RMSE < 0.2 m under gt.info) with both LGR and RANSAC.
#[test]
fn the_embedded_indoor_model_registers_the_real_pair_with_lgr_and_ransac() {
    let dir = tempfile::tempdir().unwrap();
    assemble(dir.path());
    for estimator in ["lgr", "ransac"] {
        let v = eval_json(dir.path(), "learned", &["--estimator", estimator]);
        assert_eq!(v["registered"], 1, "{estimator}: {}", v["per_pair"][0]);
    }
}
