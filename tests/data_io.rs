//! Data in and out as users bring it, end to end with the built binary: MCAP files written
//! by the Python `mcap` / `mcap-ros2-support` / `mcap-protobuf-support` writers
//! (tests/fixtures/make_mcap.py, from the real scans), the output MCAP read back by the
//! Python `mcap` reader (tests/fixtures/read_mcap.py), damaged MCAP files, scan folders in
//! natural order with their trajectory, and the other scan formats against NPY.
//!
//! The Python packages are installed by `.ci/run`; without them these tests fail under
//! `CI=true` and are skipped (with a note) elsewhere.

mod support;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use d3former_common::io::{read_npy_cloud, write_npy_cloud, write_npy_f64};
use d3former_common::{PointCloud, Transform};
use serde_json::Value;
use support::{
    assert_exit, assert_stderr_has, launch_args, real, register_json, run, run_expect, stderr,
    stdout,
};

const PAIR: &str = "3dmatch-redkitchen-0-6";
const ITERS: &str = "5000";
const PY_MODULES: &str =
    "mcap, mcap_ros2, mcap_protobuf, foxglove_schemas_protobuf, laspy, lazrs, pye57, numpy";

/// Whether the Python side is there; under CI it must be.
fn python_ready() -> bool {
    let ok = Command::new("python3")
        .args(["-c", &format!("import {PY_MODULES}")])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            std::env::var("CI").map_or(true, |v| v != "true"),
            "CI=true but the Python packages ({PY_MODULES}) are missing: .ci/run installs them"
        );
        eprintln!("skipping: python3 with {PY_MODULES} is not installed (pip install mcap mcap-ros2-support ...)");
    }
    ok
}

/// The start of a test that needs the Python side: `None` (skip) without it, else the real
/// pair's source and target and a scratch folder.
fn python_case() -> Option<(PathBuf, PathBuf, tempfile::TempDir)> {
    if !python_ready() {
        return None;
    }
    let (s, t) = pair();
    Some((s, t, tempfile::tempdir().unwrap()))
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join("fixtures")
        .join(name)
}

fn python(args: &[&str]) -> Output {
    let out = Command::new("python3")
        .args(args)
        .output()
        .expect("run python3");
    assert!(
        out.status.success(),
        "python3 {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn make_mcap(kind: &str, out: &Path, clouds: &[&Path], bad: Option<usize>) {
    let script = fixture("make_mcap.py");
    let mut args = vec![
        script.to_str().unwrap().to_string(),
        kind.to_string(),
        out.to_str().unwrap().to_string(),
    ];
    args.extend(clouds.iter().map(|p| p.to_str().unwrap().to_string()));
    if let Some(k) = bad {
        args.extend(["--bad".to_string(), k.to_string()]);
    }
    python(&args.iter().map(String::as_str).collect::<Vec<_>>());
}

fn read_mcap(path: &Path) -> Value {
    let out = python(&[
        fixture("read_mcap.py").to_str().unwrap(),
        path.to_str().unwrap(),
    ]);
    serde_json::from_slice(&out.stdout).expect("read_mcap.py prints JSON")
}

/// The real pair's clouds: source and target.
fn pair() -> (PathBuf, PathBuf) {
    (
        real(&format!("{PAIR}/source_cloud_bin_6.npy")),
        real(&format!("{PAIR}/target_cloud_bin_0.npy")),
    )
}

fn launch(input: &Path, output: &Path, extra: &[&str]) -> Output {
    let extra = [&["--ransac-iters", ITERS][..], extra].concat();
    run(&launch_args(input, output, &extra))
}

/// [`launch`], checked to exit 0.
fn launch_ok(input: &Path, output: &Path, extra: &[&str]) -> Output {
    let out = launch(input, output, extra);
    assert!(out.status.success(), "launch failed:\n{}", stderr(&out));
    out
}

/// A JSON array of numbers.
fn numbers(v: &Value) -> Vec<f64> {
    let a = v.as_array().unwrap_or_else(|| panic!("not an array: {v}"));
    a.iter().map(|x| x.as_f64().expect("number")).collect()
}

fn matrix(v: &Value) -> [[f64; 4]; 4] {
    let rows = v.as_array().expect("4 rows");
    std::array::from_fn(|r| std::array::from_fn(|c| rows[r][c].as_f64().expect("number")))
}

/// `register --json` of one pair, however it exits.
fn register_out(source: &Path, target: &Path, extra: &[&str]) -> Output {
    register_json(source, target, ITERS, extra)
}

/// [`register_out`], checked to exit 0: its JSON.
fn register(source: &Path, target: &Path, extra: &[&str]) -> Value {
    let out = register_out(source, target, extra);
    assert!(out.status.success(), "register failed: {}", stderr(&out));
    serde_json::from_str(stdout(&out).trim()).unwrap()
}

/// Each `cuts` prefix of `bytes`, named by its length: truncated copies of a good file.
fn truncations(bytes: &[u8], cuts: &[usize]) -> Vec<(String, Vec<u8>)> {
    cuts.iter()
        .map(|&k| (format!("cut at {k}"), bytes[..k].to_vec()))
        .collect()
}

/// A damaged input (`what`, written to `file`) was refused: exit 2, no panic, and an error
/// naming the file and, where `positioned` says so, where in it.
fn assert_refused(out: &Output, what: &str, file: &str, positioned: impl Fn(&str) -> bool) {
    let err = stderr(out);
    assert_eq!(
        out.status.code(),
        Some(2),
        "{what}: exit {:?}\n{err}",
        out.status.code()
    );
    assert!(!err.contains("panicked"), "{what}: {err}");
    assert!(
        err.contains(file) && positioned(&err),
        "{what}: no file and position in {err}"
    );
}

fn jsonl(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// The rotation of a unit quaternion `[x, y, z, w]`.
fn quat_matrix(q: &[f64]) -> [[f64; 3]; 3] {
    let (x, y, z, w) = (q[0], q[1], q[2], q[3]);
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
        ],
        [
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
        ],
        [
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// NaN slots make_mcap.py's `ros2` kind adds to an `n`-point cloud.
fn ros2_nan_slots(n: usize) -> usize {
    let inserted = (0..n).filter(|k| k % 97 == 50).count();
    let slots = n + inserted;
    let width = slots.div_ceil(2);
    inserted + (2 * width - slots)
}

#[test]
fn mcap_from_python_writers_registers_like_register_and_the_output_reads_back_in_python() {
    let Some((s, t, dir)) = python_case() else {
        return;
    };
    // Messages t, s, t: pair 0 registers s onto t, pair 1 t onto s.
    let expected = [register(&s, &t, &[]), register(&t, &s, &[])];
    let sizes = [
        read_npy_cloud(&t).unwrap().len(),
        read_npy_cloud(&s).unwrap().len(),
    ];
    for kind in ["foxglove-protobuf", "foxglove-json", "ros2"] {
        let input = dir.path().join(format!("{kind}.mcap"));
        make_mcap(kind, &input, &[&t, &s, &t], None);
        let output = dir.path().join(kind).join("out.mcap");
        let out = launch(&input, &output, &["--clouds"]);
        let log = stderr(&out);
        assert!(out.status.success(), "{kind}: launch failed:\n{log}");
        if kind == "ros2" {
            for n in [sizes[0], sizes[1]] {
                let msg = format!("dropped {} NaN / infinite points", ros2_nan_slots(n));
                assert!(log.contains(&msg), "{kind}: no {msg:?} in\n{log}");
            }
        }
        let lines = jsonl(&output.with_extension("jsonl"));
        assert_eq!(lines.len(), 2, "{kind}: {lines:?}");
        for (i, (line, reg)) in lines.iter().zip(&expected).enumerate() {
            assert!(line.get("error").is_none(), "{kind} pair {i}: {line}");
            assert_eq!(
                line["T_target_source"], reg["T_target_source"],
                "{kind} pair {i}: differs from register"
            );
            for key in ["fitness", "inlier_rmse_m", "inliers", "correspondences"] {
                assert_eq!(line[key], reg[key], "{kind} pair {i}: {key}");
            }
            assert_eq!(
                (line["target"].as_str(), line["source"].as_str()),
                (
                    Some(format!("/points/{i}").as_str()),
                    Some(format!("/points/{}", i + 1).as_str())
                )
            );
        }
        // The Python reader's view of our output.
        let back = read_mcap(&output);
        assert_eq!(
            back["compression"],
            serde_json::json!(["zstd"]),
            "{kind}: chunks are zstd-compressed"
        );
        assert_eq!(
            back["channels"]["/d3former/tf"],
            serde_json::json!(["protobuf", "foxglove.FrameTransform", "protobuf"])
        );
        assert_eq!(back["channels"]["/d3former/results"][0], "json");
        let meta = &back["metadata"]["d3former"];
        assert!(
            meta["config"]
                .as_str()
                .unwrap()
                .contains("\"ransac_iters\":5000"),
            "{meta}"
        );
        assert_eq!(meta["model"], "fpfh (no learned model)");
        let tf = back["tf"].as_array().unwrap();
        assert_eq!(tf.len(), 2, "{kind}: one FrameTransform per pair");
        for (i, (m, reg)) in tf.iter().zip(&expected).enumerate() {
            let t = matrix(&reg["T_target_source"]);
            assert_eq!(m["parent"], format!("/points/{i}"));
            assert_eq!(m["child"], format!("/points/{}", i + 1));
            assert_eq!(
                m["t_ns"].as_u64(),
                Some((i as u64 + 2) * 1_000_000_000),
                "the source scan's time"
            );
            let tr = numbers(&m["translation"]);
            assert_eq!(
                tr,
                [t[0][3], t[1][3], t[2][3]],
                "{kind} pair {i}: translation"
            );
            let r = quat_matrix(&numbers(&m["rotation"]));
            for a in 0..3 {
                for b in 0..3 {
                    assert!(
                        (r[a][b] - t[a][b]).abs() < 1e-9,
                        "{kind} pair {i}: rotation {r:?} vs {t:?}"
                    );
                }
            }
        }
        assert_eq!(
            back["results"].as_array().unwrap(),
            &lines,
            "{kind}: the results channel is results.jsonl"
        );
        let clouds = &back["clouds"];
        assert_eq!(
            clouds["/d3former/target"],
            serde_json::json!([[sizes[0], "/points/0"], [sizes[1], "/points/1"]])
        );
        assert_eq!(
            clouds["/d3former/source_aligned"],
            serde_json::json!([[sizes[1], "/points/0"], [sizes[0], "/points/1"]])
        );
        // One topic: a scan stream, so the trajectory is written beside the MCAP.
        let kitti =
            std::fs::read_to_string(dir.path().join(kind).join("out_poses_kitti.txt")).unwrap();
        assert_eq!(kitti.lines().count(), 3);
    }
}

#[test]
fn a_bad_message_is_an_error_line_naming_topic_and_sequence_and_the_run_goes_on() {
    let Some((s, t, dir)) = python_case() else {
        return;
    };
    let input = dir.path().join("bad.mcap");
    make_mcap("ros2", &input, &[&t, &s, &t, &s], Some(2));
    let out_dir = dir.path().join("out");
    let out = launch_ok(&input, &out_dir, &[]);
    let lines = jsonl(&out_dir.join("results.jsonl"));
    assert_eq!(lines.len(), 3);
    assert!(lines[0].get("error").is_none(), "{}", lines[0]);
    for line in &lines[1..] {
        let e = line["error"]
            .as_str()
            .unwrap_or_else(|| panic!("pair should fail: {line}"));
        assert!(
            e.contains("topic /points message sequence 2") && e.contains("CDR ends inside"),
            "{e}"
        );
    }
    let kitti = std::fs::read_to_string(out_dir.join("poses_kitti.txt")).unwrap();
    assert_eq!(
        kitti.lines().count(),
        4,
        "a pose per scan, failed pairs included"
    );
    let tum = std::fs::read_to_string(out_dir.join("poses_tum.txt")).unwrap();
    assert_eq!(
        tum.lines().filter(|l| l.starts_with("# pair")).count(),
        2,
        "{tum}"
    );
    assert_stderr_has(&out, &["trajectory: pair 1 failed"]);
    // The first message bad: the scene is detected from the first pair that loads.
    make_mcap("ros2", &input, &[&t, &s, &t], Some(0));
    launch_ok(&input, &dir.path().join("out0"), &[]);
    let lines = jsonl(&dir.path().join("out0").join("results.jsonl"));
    let mut errors: Vec<bool> = vec![false; 2];
    for l in &lines {
        errors[l["pair"].as_u64().unwrap() as usize] = l.get("error").is_some();
    }
    assert_eq!(errors, [true, false], "{lines:?}");
}

#[test]
fn truncated_and_lying_mcap_files_exit_2_with_file_and_byte() {
    let Some((s, t, dir)) = python_case() else {
        return;
    };
    let good = dir.path().join("good.mcap");
    make_mcap("foxglove-protobuf", &good, &[&t, &s], None);
    // A topic that is not there, or --topic on a folder: usage errors naming what exists.
    let out = launch(&good, &dir.path().join("out"), &["--topic", "/nope"]);
    assert_exit(&out, 2);
    assert_stderr_has(
        &out,
        &["no topic \"/nope\" (point-cloud topics: [\"/points\"])"],
    );
    let out = launch(
        &real(PAIR),
        &dir.path().join("out"),
        &["--topic", "/points"],
    );
    assert_exit(&out, 2);
    assert_stderr_has(&out, &["--topic is for an .mcap input"]);
    let bytes = std::fs::read(&good).unwrap();
    let n = bytes.len();
    let mut cases = truncations(
        &bytes,
        &[0, 5, 8, 12, 40, n / 3, n / 2, n - 40, n - 9, n - 1],
    );
    let mut magic = bytes.clone();
    magic[1] = b'X';
    cases.push(("bad magic".into(), magic));
    // The first record (the header) claims far more bytes than the file has.
    let mut lying = bytes.clone();
    lying[9..17].copy_from_slice(&(u64::MAX / 4).to_le_bytes());
    cases.push(("lying record length".into(), lying));
    // Compressed chunk bytes flipped: zstd reports the corruption.
    let mut corrupt = bytes.clone();
    let at = bytes
        .windows(4)
        .position(|w| w == b"zstd")
        .expect("a zstd chunk")
        + 40;
    corrupt[at..at + 20].iter_mut().for_each(|b| *b ^= 0xff);
    cases.push(("corrupt chunk".into(), corrupt));
    for (what, data) in cases {
        let path = dir.path().join("damaged.mcap");
        std::fs::write(&path, &data).unwrap();
        let out = launch(&path, &dir.path().join("out"), &[]);
        assert_refused(&out, &what, "damaged.mcap", |e| e.contains("byte "));
    }
}

/// A rigid motion: rotation `deg` about z, then translation `t`.
fn motion(deg: f64, t: [f64; 3]) -> Transform {
    let (s, c) = deg.to_radians().sin_cos();
    let mut m = Transform::identity();
    m[(0, 0)] = c;
    m[(0, 1)] = -s;
    m[(1, 0)] = s;
    m[(1, 1)] = c;
    for (i, v) in t.iter().enumerate() {
        m[(i, 3)] = *v;
    }
    m
}

#[test]
fn a_scan_folder_is_paired_in_natural_order_and_gets_kitti_and_tum_trajectories() {
    let base = read_npy_cloud(&real(&format!("{PAIR}/target_cloud_bin_0.npy"))).unwrap();
    let base = PointCloud::new(base.points.iter().step_by(2).copied().collect());
    let dir = tempfile::tempdir().unwrap();
    let scans = dir.path().join("scans");
    std::fs::create_dir_all(&scans).unwrap();
    // Scan k seen from pose G_k (scan 1 at the identity): its points are G_k^-1 * world.
    let truth: Vec<Transform> = (0..12)
        .map(|k| motion(3.0 * k as f64, [0.05 * k as f64, 0.02 * k as f64, 0.0]))
        .collect();
    for (k, g) in truth.iter().enumerate() {
        let local = base.transformed(&g.try_inverse().unwrap());
        write_npy_cloud(&scans.join(format!("cloud_bin_{}.npy", k + 1)), &local).unwrap();
    }
    std::fs::write(scans.join("notes.txt"), "not a scan\n").unwrap();
    let out_dir = dir.path().join("out");
    launch_ok(&scans, &out_dir, &[]);
    let lines = jsonl(&out_dir.join("results.jsonl"));
    let mut pairs: Vec<(u64, String, String)> = lines
        .iter()
        .map(|l| {
            (
                l["pair"].as_u64().unwrap(),
                l["target"].as_str().unwrap().to_string(),
                l["source"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    pairs.sort();
    let want: Vec<(u64, String, String)> = (1..12)
        .map(|k| {
            (
                k as u64 - 1,
                format!("cloud_bin_{k}"),
                format!("cloud_bin_{}", k + 1),
            )
        })
        .collect();
    assert_eq!(pairs, want, "pairs 1-2, 2-3, ..., 11-12");
    let kitti = std::fs::read_to_string(out_dir.join("poses_kitti.txt")).unwrap();
    let poses: Vec<Vec<f64>> = kitti
        .lines()
        .map(|l| l.split_whitespace().map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(poses.len(), 12, "12 poses");
    assert!(poses.iter().all(|p| p.len() == 12));
    assert_eq!(
        poses[0],
        [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        "first scan at the identity"
    );
    for (k, (p, g)) in poses.iter().zip(&truth).enumerate() {
        let err =
            ((p[3] - g[(0, 3)]).powi(2) + (p[7] - g[(1, 3)]).powi(2) + (p[11] - g[(2, 3)]).powi(2))
                .sqrt();
        assert!(
            err < 0.05,
            "scan {}: accumulated pose {err:.4} m from the truth",
            k + 1
        );
    }
    let tum = std::fs::read_to_string(out_dir.join("poses_tum.txt")).unwrap();
    let rows: Vec<&str> = tum.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(rows.len(), 12);
    assert!(
        rows.iter()
            .enumerate()
            .all(|(k, r)| r.split_whitespace().count() == 8 && r.starts_with(&format!("{k} "))),
        "{tum}"
    );
}

#[test]
fn other_formats_and_nan_points_register_like_the_npy() {
    let (s, t) = pair();
    let reference = register(&s, &t, &[]);
    let src = read_npy_cloud(&s).unwrap();
    let dir = tempfile::tempdir().unwrap();
    // (N, 4) float64 with an intensity column.
    let n4: Vec<f64> = src
        .points
        .iter()
        .enumerate()
        .flat_map(|(i, p)| [p[0] as f64, p[1] as f64, p[2] as f64, i as f64])
        .collect();
    let npy4 = dir.path().join("source4.npy");
    write_npy_f64(&npy4, &[src.len(), 4], &n4).unwrap();
    // Text clouds with the same values.
    let xyz = dir.path().join("source.xyz");
    let text: String = src
        .points
        .iter()
        .map(|p| format!("{} {} {} 0.5\n", p[0], p[1], p[2]))
        .collect();
    std::fs::write(&xyz, &text).unwrap();
    let pts = dir.path().join("source.pts");
    std::fs::write(&pts, format!("{}\n{text}", src.len())).unwrap();
    for path in [&npy4, &xyz, &pts] {
        let v = register(path, &t, &[]);
        assert_eq!(
            v["T_target_source"],
            reference["T_target_source"],
            "{}",
            path.display()
        );
    }
    // NaN rows, as an organised cloud has them: dropped and counted, same result; --strict: exit 2.
    let mut with_nan = Vec::new();
    for (i, p) in src.points.iter().enumerate() {
        if i % 50 == 7 {
            with_nan.extend([f64::NAN, f64::NAN, f64::NAN]);
        }
        with_nan.extend([p[0] as f64, p[1] as f64, p[2] as f64]);
    }
    let n_nan = (0..src.len()).filter(|i| i % 50 == 7).count();
    let nan = dir.path().join("source_nan.npy");
    write_npy_f64(&nan, &[with_nan.len() / 3, 3], &with_nan).unwrap();
    let out = register_out(&nan, &t, &[]);
    assert_exit(&out, 0);
    assert_stderr_has(&out, &[&format!("dropped {n_nan} NaN / infinite points")]);
    let v: Value = serde_json::from_str(stdout(&out).trim()).unwrap();
    assert_eq!(v["T_target_source"], reference["T_target_source"]);
    let (nan, t) = (nan.to_str().unwrap(), t.to_str().unwrap());
    run_expect(
        &["register", nan, t, "--strict"],
        2,
        &["source_nan.npy: point 7: coordinate NaN"],
    );
}

fn make_scan(args: &[&str]) {
    let script = fixture("make_scans.py");
    let mut all = vec![script.to_str().unwrap()];
    all.extend_from_slice(args);
    python(&all);
}

/// `{name}.{kind}` (LAS or LAZ by laspy) in `dir` from `source`'s points, and beside it
/// `{name}_{kind}.npy`, the same points as read back from it.
fn make_las(dir: &Path, kind: &str, name: &str, source: &Path) -> (PathBuf, PathBuf) {
    let scan = dir.join(format!("{name}.{kind}"));
    let same = dir.join(format!("{name}_{kind}.npy"));
    make_scan(&[
        kind,
        scan.to_str().unwrap(),
        source.to_str().unwrap(),
        same.to_str().unwrap(),
    ]);
    (scan, same)
}

#[test]
fn las_and_laz_by_laspy_and_e57_by_libe57format_register_like_the_same_points_in_npy() {
    let Some((s, t, dir)) = python_case() else {
        return;
    };
    for kind in ["las", "laz"] {
        let (scan, same) = make_las(dir.path(), kind, "source", &s);
        let (a, b) = (register(&scan, &t, &[]), register(&same, &t, &[]));
        assert_eq!(
            a["T_target_source"], b["T_target_source"],
            "{kind} vs the same points in NPY"
        );
        assert_eq!(a["fitness"], b["fitness"]);
    }
    let e57 = dir.path().join("source.e57");
    make_scan(&["e57", e57.to_str().unwrap(), s.to_str().unwrap()]);
    let (a, b) = (register(&e57, &t, &[]), register(&s, &t, &[]));
    assert_eq!(
        a["T_target_source"], b["T_target_source"],
        "e57 vs npy (float64 cartesian, exact)"
    );
}

#[test]
fn truncated_and_lying_las_laz_and_e57_exit_2_with_file_and_byte() {
    let Some((s, t, dir)) = python_case() else {
        return;
    };
    let mut files = Vec::new();
    for kind in ["las", "laz"] {
        files.push(make_las(dir.path(), kind, "good", &s).0);
    }
    let e57 = dir.path().join("good.e57");
    make_scan(&["e57", e57.to_str().unwrap(), s.to_str().unwrap()]);
    files.push(e57);
    for good in files {
        let ext = good.extension().unwrap().to_str().unwrap().to_string();
        let bytes = std::fs::read(&good).unwrap();
        let n = bytes.len();
        let mut cases = truncations(
            &bytes,
            &[0, 3, 47, 100, 226, 300, 1000, n / 2, n - 20, n - 1],
        );
        let mut lying = bytes.clone();
        if ext == "e57" {
            // Physical length (u64 at 16) far beyond the file; then an XML section past the end.
            lying[16..24].copy_from_slice(&(1u64 << 40).to_le_bytes());
            let mut xml = bytes.clone();
            xml[32..40].copy_from_slice(&(1u64 << 40).to_le_bytes());
            cases.push(("lying XML length".into(), xml));
        } else {
            // Point counts (legacy u32 at 107, LAS 1.4 u64 at 247) far beyond the data.
            lying[107..111].copy_from_slice(&(u32::MAX / 2).to_le_bytes());
            lying[247..255].copy_from_slice(&(1u64 << 31).to_le_bytes());
        }
        cases.push(("lying count".into(), lying));
        for (what, data) in cases {
            let path = dir.path().join(format!("damaged.{ext}"));
            std::fs::write(&path, &data).unwrap();
            let out = run(&["register", path.to_str().unwrap(), t.to_str().unwrap()]);
            // The position: a byte offset, or for LAZ (decoded by the laz crate) a point index.
            let at = |e: &str| e.contains("byte ") || (ext == "laz" && e.contains("point "));
            assert_refused(
                &out,
                &format!("{ext} {what}"),
                &format!("damaged.{ext}"),
                at,
            );
        }
    }
}

/// Every LAS / LAZ input that once crashed a reader (`fuzz/regressions/las`: lying counts,
/// 2-45 GB allocations, a panicking decoder) gives `register` exit 2 and a one-line error
/// naming the file, with no panic report.
#[test]
fn the_las_inputs_that_crashed_the_fuzzer_exit_2_without_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let regressions = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/regressions/las");
    let mut n = 0;
    for entry in std::fs::read_dir(regressions).unwrap().flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let ext = if name.starts_with("laz") {
            "laz"
        } else {
            "las"
        };
        let path = dir.path().join(format!("{name}.{ext}"));
        std::fs::copy(entry.path(), &path).unwrap();
        let p = path.to_str().unwrap();
        let out = run(&["register", p, p]);
        // The file is named; these inputs need not say where in it.
        assert_refused(&out, &name, &format!("{name}.{ext}"), |_| true);
        n += 1;
    }
    assert!(n >= 7, "only {n} regression inputs");
}
