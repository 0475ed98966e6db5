//! `d3former bench scale` and the superpoint budget end to end, on the real 3DMatch pair.

mod support;

use support::{real, run, stderr, stdout};

fn pair() -> [String; 3] {
    let p = |f: &str| {
        real(&format!("3dmatch-redkitchen-0-6/{f}"))
            .display()
            .to_string()
    };
    [
        p("source_cloud_bin_6.npy"),
        p("target_cloud_bin_0.npy"),
        p("T_target_source.txt"),
    ]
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
    let [s, t, g] = pair();
    let out = run(&[
        "bench",
        "scale",
        &s,
        &t,
        "--gt",
        &g,
        "--method",
        "fpfh",
        "--tiles",
        "1,2",
        "--ransac-iters",
        "20000",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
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
    let [s, t, g] = pair();
    let out = run(&[
        "bench",
        "scale",
        &s,
        &t,
        "--gt",
        &g,
        "--method",
        "learned",
        "--tiles",
        "1",
        "--max-superpoints",
        "200",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    let r = rows(&text);
    // The real pair has 299 + 411 superpoints: both capped to 200.
    assert_eq!(r[0][1], "200 + 200", "{text}");
    // The default budget (1024) leaves the real pair's superpoints as they are.
    let out = run(&[
        "bench", "scale", &s, &t, "--gt", &g, "--method", "learned", "--tiles", "1",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(rows(&stdout(&out))[0][1], "299 + 411", "{}", stdout(&out));
    // A zero budget is bad input.
    let out = run(&[
        "register",
        &s,
        &t,
        "--method",
        "learned",
        "--max-superpoints",
        "0",
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("--max-superpoints"),
        "{}",
        stderr(&out)
    );
}
