use super::{data_dir, tmp};
use crate::io::*;
use std::fs;
use std::path::Path;

fn real(rel: &str) -> std::path::PathBuf {
    data_dir().join("real").join(rel)
}

fn copy(from: &Path, to: &Path) {
    fs::copy(from, to).unwrap();
}

#[test]
fn official_layout_with_evaluation_folder() {
    let d = tmp();
    let frag = d.path().join("7-scenes-redkitchen");
    let eval = d.path().join("7-scenes-redkitchen-evaluation");
    fs::create_dir_all(&frag).unwrap();
    fs::create_dir_all(&eval).unwrap();
    copy(
        &real("3dmatch-redkitchen-0-6/target_cloud_bin_0.npy"),
        &frag.join("cloud_bin_0.npy"),
    );
    copy(
        &real("3dmatch-redkitchen-0-6/source_cloud_bin_6.npy"),
        &frag.join("cloud_bin_6.npy"),
    );
    for f in ["gt.log", "gt.info", "gt_overlap.log"] {
        copy(&real("3dmatch-benchmark-redkitchen").join(f), &eval.join(f));
    }
    let b = ThreeDMatchBenchmark::open(d.path()).unwrap();
    assert_eq!(b.scenes.len(), 1);
    let s = &b.scenes[0];
    assert_eq!(
        (s.name.as_str(), &s.fragment_dir, &s.gt_dir),
        ("7-scenes-redkitchen", &frag, &eval)
    );
    assert_eq!(b.num_pairs(), 506);
    let p06 = s
        .pairs
        .iter()
        .find(|p| (p.target, p.source) == (0, 6))
        .unwrap();
    assert_eq!(p06.overlap, Some(0.3483));
    assert!(p06.info.is_some());
    assert_eq!(s.fragment_path(6).unwrap(), frag.join("cloud_bin_6.npy"));
    assert_eq!(
        read_cloud(s.fragment_path(0).unwrap()).unwrap().len(),
        18977
    );
    match s.fragment_path(1).unwrap_err() {
        ScanError::BadLayout { path, .. } => assert_eq!(path, frag.join("cloud_bin_1.ply")),
        e => panic!("{e}"),
    }
    assert!(matches!(
        b.check_fragments().unwrap_err(),
        ScanError::BadLayout { .. }
    ));
}

#[test]
fn gt_beside_fragments_and_mixed_roots() {
    let d = tmp();
    let t = read_transform(real("3dmatch-redkitchen-0-6/T_target_source.txt")).unwrap();
    let pair = GtPair {
        target: 0,
        source: 6,
        num_fragments: 7,
        t_target_source: t,
        info: None,
        overlap: Some(0.35),
    };
    let a = d.path().join("a-scene");
    fs::create_dir_all(&a).unwrap();
    crate::io::write_ply(
        &a.join("cloud_bin_0.ply"),
        &read_cloud(real("3dmatch-redkitchen-0-6/target_cloud_bin_0.npy")).unwrap(),
    )
    .unwrap();
    copy(
        &real("3dmatch-redkitchen-0-6/source_cloud_bin_6.npy"),
        &a.join("cloud_bin_6.npy"),
    );
    write_gt_log(a.join("gt.log"), std::slice::from_ref(&pair)).unwrap();
    write_gt_overlap(a.join("gt_overlap.log"), std::slice::from_ref(&pair)).unwrap();
    // A second scene in the official layout, and a folder that is no scene.
    let b = d.path().join("b-scene");
    let be = d.path().join("b-scene-evaluation");
    fs::create_dir_all(&b).unwrap();
    fs::create_dir_all(&be).unwrap();
    fs::create_dir_all(d.path().join("notes")).unwrap();
    copy(
        &real("3dmatch-redkitchen-0-6/source_cloud_bin_6.npy"),
        &b.join("cloud_bin_6.npy"),
    );
    write_gt_log(be.join("gt.log"), std::slice::from_ref(&pair)).unwrap();
    let bench = ThreeDMatchBenchmark::open(d.path()).unwrap();
    let names: Vec<&str> = bench.scenes.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["a-scene", "b-scene"]);
    assert_eq!(bench.scenes[0].pairs, vec![pair.clone()]);
    assert_eq!(
        bench.scenes[0].fragment_path(0).unwrap(),
        a.join("cloud_bin_0.ply")
    );
    assert!(bench.scenes[1].fragment_path(0).is_err());
    // Single-scene root.
    let one = ThreeDMatchBenchmark::open(&a).unwrap();
    assert_eq!(
        (one.scenes.len(), one.scenes[0].name.as_str()),
        (1, "a-scene")
    );
    one.check_fragments().unwrap();
}

#[test]
fn bad_layouts() {
    let d = tmp();
    assert!(matches!(
        ThreeDMatchBenchmark::open(d.path()).unwrap_err(),
        ScanError::BadLayout { .. }
    ));
    let s = d.path().join("s");
    fs::create_dir_all(&s).unwrap();
    fs::write(s.join("cloud_bin_0.ply"), b"").unwrap();
    match ThreeDMatchBenchmark::open(d.path()).unwrap_err() {
        ScanError::BadLayout { msg, .. } => assert!(msg.contains("no gt.log"), "{msg}"),
        e => panic!("{e}"),
    }
    fs::remove_dir_all(&s).unwrap();
    fs::create_dir_all(d.path().join("t-evaluation")).unwrap();
    assert!(matches!(
        ThreeDMatchBenchmark::open(d.path()).unwrap_err(),
        ScanError::BadLayout { .. }
    ));
    assert!(matches!(
        ThreeDMatchBenchmark::open(d.path().join("missing")).unwrap_err(),
        ScanError::Io { .. }
    ));
}

#[test]
fn split_roots() {
    let frags = tmp();
    let gts = tmp();
    fs::create_dir_all(frags.path().join("k")).unwrap();
    fs::create_dir_all(gts.path().join("k")).unwrap();
    fs::create_dir_all(gts.path().join("empty")).unwrap();
    copy(
        &real("3dmatch-benchmark-redkitchen/gt.log"),
        &gts.path().join("k/gt.log"),
    );
    let b = ThreeDMatchBenchmark::open_split(frags.path(), gts.path()).unwrap();
    assert_eq!(b.scenes.len(), 1);
    assert_eq!(b.scenes[0].fragment_dir, frags.path().join("k"));
    assert_eq!(b.num_pairs(), 506);
    assert!(b.scenes[0].pairs.iter().all(|p| p.info.is_none()));
    assert!(matches!(
        ThreeDMatchBenchmark::open_split(gts.path(), frags.path()).unwrap_err(),
        ScanError::BadLayout { .. }
    ));
}

#[test]
fn a_name_list_skips_blanks_and_comments_and_a_missing_one_names_its_file() {
    let d = tmp();
    let list = d.path().join("val.txt");
    fs::write(&list, "# val scenes\n  scene-a \n\n\tscene-b\r\n").unwrap();
    assert_eq!(read_name_list(&list).unwrap(), ["scene-a", "scene-b"]);
    let gone = d.path().join("test.txt");
    assert!(read_name_list(&gone)
        .unwrap_err()
        .to_string()
        .contains("test.txt"));
}
