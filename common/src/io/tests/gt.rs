use super::{data_dir, read_err, tmp};
use crate::io::*;

fn bench_dir() -> std::path::PathBuf {
    data_dir().join("real/3dmatch-benchmark-redkitchen")
}

#[test]
fn reads_real_gt_files() {
    let log = read_gt_log(bench_dir().join("gt.log")).unwrap();
    assert_eq!(log.len(), 506);
    assert_eq!(
        (log[0].target, log[0].source, log[0].num_fragments),
        (0, 1, 60)
    );
    assert_eq!(log[0].t_target_source[(0, 0)], 0.996926560);
    assert_eq!(log[0].t_target_source[(0, 3)], -0.115576939);
    assert!(log
        .iter()
        .all(|p| p.num_fragments == 60 && p.info.is_none()));
    let p06 = log.iter().find(|p| (p.target, p.source) == (0, 6)).unwrap();
    let t =
        read_transform(data_dir().join("real/3dmatch-redkitchen-0-6/T_target_source.txt")).unwrap();
    assert!((p06.t_target_source - t).abs().max() < 1e-8);
    let info = read_gt_info(bench_dir().join("gt.info")).unwrap();
    assert_eq!(info.len(), 506);
    assert_eq!(
        (info[0].info[(0, 0)], info[0].info[(0, 4)]),
        (5000.0, 1.08436729e4)
    );
    assert_eq!(info[0].info[(4, 0)], info[0].info[(0, 4)]);
    let ov = read_gt_overlap(bench_dir().join("gt_overlap.log")).unwrap();
    assert_eq!(ov.len(), 1770);
    assert_eq!(
        ov[0],
        GtOverlap {
            target: 0,
            source: 1,
            overlap: 0.8017
        }
    );
    assert_eq!(
        ov[1769],
        GtOverlap {
            target: 58,
            source: 59,
            overlap: 0.7272
        }
    );
}

#[test]
fn writers_round_trip_the_real_files() {
    let d = tmp();
    let b = ThreeDMatchBenchmark::open(bench_dir()).unwrap();
    let pairs = &b.scenes[0].pairs;
    assert!(pairs
        .iter()
        .all(|p| p.info.is_some() && p.overlap.is_some()));
    for name in ["gt.log", "gt.info", "gt_overlap.log"] {
        let p = d.path().join(name);
        match name {
            "gt.log" => write_gt_log(&p, pairs).unwrap(),
            "gt.info" => write_gt_info(&p, pairs).unwrap(),
            _ => write_gt_overlap(&p, pairs).unwrap(),
        }
    }
    let again = ThreeDMatchBenchmark::open(d.path()).unwrap();
    assert_eq!(&again.scenes[0].pairs, pairs);
}

const BLOCK: &str = "0 1 3\n1 0 0 0.5\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";

#[test]
fn cut_short_and_garbage_gt_files() {
    let d = tmp();
    let log = |name: &str, text: &str| read_err(&d, name, text.as_bytes(), |p| read_gt_log(p));
    let cut = format!("{BLOCK}2 1 3\n1 0 0 0\n0 1 0 0\n");
    assert_err!(
        log("cut.log", &cut),
        BlockCutShort, line: 6, header: "2 1 3", expected: 4, found: 2
    );
    // Cut short by the next block's header.
    let cut2 = format!("0 1 3\n1 0 0 0\n{BLOCK}");
    assert_err!(log("cut2.log", &cut2), BlockCutShort, line: 1, found: 1);
    let garbage = BLOCK.replace("0 1 0 0", "0 x 0 0");
    assert_err!(log("g.log", &garbage), BadNumber, line: 3);
    let wide = BLOCK.replace("0 1 0 0", "0 1 0 0 0");
    assert_err!(log("w.log", &wide), BadNumber, line: 3);
    let header = BLOCK.replace("0 1 3", "0 1");
    assert_err!(log("h.log", &header), BadHeader, at: Pos::Line(1));
    let not_rigid = format!("{BLOCK}{}", BLOCK.replace("1 0 0 0.5", "3 0 0 0.5"));
    assert_err!(log("r.log", &not_rigid), BadTransform, at: Pos::Line(6));
    let inf = BLOCK.replace("0.5", "inf");
    assert_err!(log("n.log", &inf), BadNumber, line: 2);
    let info = "0 1 3\n1 0 0 0 0 0\n0 1 0 0 0 0\n0 0 1 0 0 0\n0 0 0 1 0 0\n0 0 0 0 1 0\n";
    assert_err!(
        read_err(&d, "gt.info", info.as_bytes(), |p| read_gt_info(p)),
        BlockCutShort, line: 1, expected: 6, found: 5
    );
    let overlap = |name: &str, text: &[u8]| read_err(&d, name, text, |p| read_gt_overlap(p));
    assert_err!(overlap("o.log", b"0,1,0.5\n0,2\n"), BadNumber, line: 2);
    assert_err!(overlap("o2.log", b"0 1 1.5\n"), BadNumber, line: 1);
}
