//! `d3former bench scale`, `bench model` and the superpoint budget end to end, on the real
//! 3DMatch pair.

mod support;

use support::{real_pair_args as pair, run_expect, run_json, run_ok, stdout};

/// `bench scale SOURCE TARGET --gt GT --method METHOD EXTRA..` on the real pair, checked to
/// exit 0: its stdout (the table).
fn bench_scale(method: &str, extra: &[&str]) -> String {
    let [s, t, g] = pair();
    let mut args = vec!["bench", "scale", &s, &t, "--gt", &g, "--method", method];
    args.extend_from_slice(extra);
    stdout(&run_ok(&args))
}

/// The table's data rows: `| points | work size | ...`.
fn rows(out: &str) -> Vec<Vec<String>> {
    out.lines()
        .filter(|l| l.starts_with("| ") && l.contains(" + ") && !l.starts_with("| points"))
        .map(|l| {
            l.trim_matches('|')
                .split('|')
                .map(|c| c.trim().to_string())
                .collect()
        })
        .collect()
}

#[test]
fn fpfh_scale_table_tiles_the_pair_and_keeps_it_registered() {
    let text = bench_scale("fpfh", &["--tiles", "1,2", "--ransac-iters", "20000"]);
    let r = rows(&text);
    assert_eq!(r.len(), 2, "{text}");
    // Twice the points in the second row, source + target.
    assert_eq!(r[0][0], "15953 + 18977", "{text}");
    assert_eq!(r[1][0], "31906 + 37954", "{text}");
    // The ground truth still registers the tiled pair: both rows are registered.
    for row in &r {
        let err = row.last().unwrap();
        let rre: f64 = err.split('°').next().unwrap().parse().unwrap();
        let rte: f64 = err
            .split(" / ")
            .nth(1)
            .unwrap()
            .trim_end_matches(" m")
            .parse()
            .unwrap();
        assert!(rre < 5.0 && rte < 0.2, "{err} in {text}");
    }
    assert!(text.contains("| exponent a (time ~ n^a) |"), "{text}");
    assert!(text.contains("MB"), "peak RSS missing: {text}");
}

#[test]
fn the_superpoint_budget_is_honoured_end_to_end() {
    let text = bench_scale("learned", &["--tiles", "1", "--max-superpoints", "200"]);
    let r = rows(&text);
    // The real pair has 299 + 411 superpoints: both capped to 200.
    assert_eq!(r[0][1], "200 + 200", "{text}");
    // The default budget (1024) leaves the real pair's superpoints as they are.
    let text = bench_scale("learned", &["--tiles", "1"]);
    assert_eq!(rows(&text)[0][1], "299 + 411", "{text}");
    // A zero budget is bad input.
    let [s, t, _] = pair();
    let args = [
        "register",
        &s,
        &t,
        "--method",
        "learned",
        "--max-superpoints",
        "0",
    ];
    run_expect(&args, 2, &["--max-superpoints"]);
}

#[test]
fn model_profile_names_every_stage_and_its_flops_add_up() {
    let [s, t, g] = pair();
    let r = run_json(&[
        "bench",
        "model",
        &s,
        &t,
        "--repeat",
        "2",
        "--estimator",
        "lgr",
        "--train-gt",
        &g,
        "--json",
        "-",
    ]);
    assert_eq!(r["preset"], "indoor-small-cyl");
    let rows = r["rows"].as_array().unwrap();
    let row = |step: &str| {
        rows.iter()
            .find(|x| x["step"] == step)
            .unwrap_or_else(|| panic!("no row {step} in {rows:?}"))
    };
    let f = |step: &str, key: &str| row(step)[key].as_f64().unwrap();
    // indoor-small(-cyl): 3 stages (2 + 3 + 3 encoder blocks and a decoder) per cloud, and
    // 3 x (self, sal, cross) on each cloud.
    for step in [
        "pyramid",
        "backbone.encoder1_1",
        "backbone.encoder3_3",
        "fedl.segmentation",
        "fedl.geometry",
        "rkdl.superpoint_matching",
        "rkdl.sinkhorn",
        "pose",
    ] {
        assert!(f(step, "ms") > 0.0, "{step}");
    }
    assert_eq!(f("backbone.encoder2_1", "calls"), 2.0);
    assert_eq!(f("fedl.self", "calls"), 6.0);
    assert_eq!(f("fedl.self.geo_scores", "calls"), 6.0);
    assert_eq!(f("fedl.cross", "calls"), 6.0);
    // A parent without its own count is the sum of its direct children.
    let kids: f64 = rows
        .iter()
        .filter(|x| {
            let s = x["step"].as_str().unwrap();
            s.starts_with("backbone.") && s.matches('.').count() == 1
        })
        .map(|x| x["gflop"].as_f64().unwrap())
        .sum();
    assert!(kids > 0.5, "backbone {kids} GFLOP");
    assert!((f("backbone", "gflop") - kids).abs() < 1e-9);
    assert!(f("fedl.self.geo_scores", "gflop") < f("fedl.self", "gflop"));
    for x in rows {
        let (gf, ms, rate) = (
            x["gflop"].as_f64().unwrap(),
            x["ms"].as_f64().unwrap(),
            x["gflops_per_s"].as_f64().unwrap(),
        );
        if gf > 0.0 {
            assert!((rate - gf / (ms / 1e3)).abs() <= 1e-6 * rate, "{x}");
        }
    }
    // The top-level steps happen one after another inside the end-to-end time.
    let top: f64 = rows
        .iter()
        .filter(|x| !x["step"].as_str().unwrap().contains('.'))
        .map(|x| x["ms"].as_f64().unwrap())
        .sum();
    let e2e = r["end_to_end_ms"].as_f64().unwrap();
    assert!(
        top > 0.5 * e2e && top <= e2e * 1.05,
        "top {top} ms, end to end {e2e} ms"
    );
    assert!(r["matmul_peak_gflops"].as_f64().unwrap() > 1.0);
    // The training step: the same forward with its graph, the losses, and a backward that
    // really runs (trainable variables) and holds the position scores' own backward.
    let train = r["train"]["rows"].as_array().unwrap();
    let trow = |step: &str| {
        train
            .iter()
            .find(|x| x["step"] == step)
            .unwrap_or_else(|| panic!("no training row {step} in {train:?}"))
    };
    assert_eq!(trow("fedl.self")["calls"], 6);
    assert_eq!(trow("backward.geo_scores")["calls"], 6);
    for step in ["backbone", "loss_coarse", "rkdl", "loss_fine"] {
        assert!(trow(step)["ms"].as_f64().unwrap() > 0.0, "{step}");
    }
    let (bwd, kernel) = (
        trow("backward")["ms"].as_f64().unwrap(),
        trow("backward.geo_scores")["ms"].as_f64().unwrap(),
    );
    assert!(
        kernel > 0.0 && bwd >= kernel,
        "backward {bwd} ms, position scores {kernel} ms"
    );
    assert!(r["train"]["step_ms"].as_f64().unwrap() >= bwd);
    assert!(r["peak_rss_mb"].as_f64().unwrap() > 10.0);
}
