//! The generator's realism check in test size: the classical FPFH path on a small
//! generated 3DMatch-like / 3DLoMatch-like set, beside the real indoor pair.
//! (Full size: `d3former synth indoor --out DIR` then `d3former eval --benchmark
//! 3dmatch|3dlomatch --root DIR/<benchmark> --method fpfh --json -`.)

mod support;

use support::{real_pair_args, run_json, synth_indoor};

fn fpfh_eval(root: &std::path::Path, benchmark: &str) -> serde_json::Value {
    let root = root.join(benchmark);
    run_json(&[
        "eval",
        "--benchmark",
        benchmark,
        "--root",
        root.to_str().unwrap(),
        "--method",
        "fpfh",
        "--ransac-iters",
        "20000",
        "--json",
        "-",
    ])
}

#[test]
fn fpfh_recall_on_synthetic_pairs_beside_the_real_pair() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("indoor");
    synth_indoor(&data, "2", "6", "11");
    let m = fpfh_eval(&data, "3dmatch");
    let lo = fpfh_eval(&data, "3dlomatch");
    let [s, t, g] = real_pair_args();
    let reg = run_json(&["register", &s, &t, "--method", "fpfh", "--gt", &g, "--json"]);
    let real_ok = reg["rre_deg"].as_f64().unwrap() < 15.0 && reg["rte_m"].as_f64().unwrap() < 0.3;
    eprintln!(
        "FPFH RR: synthetic 3DMatch-like {} ({} pairs), 3DLoMatch-like {} ({} pairs); real pair registered: {real_ok}",
        m["rr"], m["pairs"], lo["rr"], lo["pairs"]
    );
    assert!(
        m["pairs"].as_u64().unwrap() > 0,
        "no 3DMatch-like pairs: {m}"
    );
    // The generated pairs must be registrable by the classical method at all ...
    assert!(
        m["rr"].as_f64().unwrap() >= 0.3,
        "synthetic 3DMatch-like RR too low: {m}"
    );
    // ... and low overlap must be harder than high overlap, as on real scans.
    if lo["pairs"].as_u64().unwrap() > 0 {
        assert!(
            lo["rr"].as_f64().unwrap() <= m["rr"].as_f64().unwrap(),
            "3DLoMatch-like easier than 3DMatch-like: {lo} vs {m}"
        );
    }
    assert!(real_ok, "the real pair: {reg}");
}
