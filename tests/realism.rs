//! The generator's realism check in test size: the classical FPFH path on a small
//! generated 3DMatch-like / 3DLoMatch-like set, beside the real indoor pair.
//! (Full size: `d3former synth indoor --out DIR` then `d3former eval --benchmark
//! 3dmatch|3dlomatch --root DIR/<benchmark> --method fpfh --json -`.)

mod support;

use support::{json, real, run, stderr};

fn fpfh_eval(root: &std::path::Path, benchmark: &str) -> serde_json::Value {
    let root = root.join(benchmark);
    let out = run(&[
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
    ]);
    assert!(out.status.success(), "{benchmark}: {}", stderr(&out));
    json(&out)
}

#[test]
fn fpfh_recall_on_synthetic_pairs_beside_the_real_pair() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("indoor");
    let out = run(&[
        "synth",
        "indoor",
        "--out",
        data.to_str().unwrap(),
        "--scenes",
        "2",
        "--fragments-per-scene",
        "6",
        "--seed",
        "11",
    ]);
    assert!(out.status.success(), "synth: {}", stderr(&out));
    let m = fpfh_eval(&data, "3dmatch");
    let lo = fpfh_eval(&data, "3dlomatch");
    let r = real("3dmatch-redkitchen-0-6");
    let reg = run(&[
        "register",
        r.join("source_cloud_bin_6.npy").to_str().unwrap(),
        r.join("target_cloud_bin_0.npy").to_str().unwrap(),
        "--method",
        "fpfh",
        "--gt",
        r.join("T_target_source.txt").to_str().unwrap(),
        "--json",
    ]);
    let reg = json(&reg);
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
