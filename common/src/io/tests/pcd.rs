use super::{data_dir, put, tmp};
use crate::io::*;
use crate::PointCloud;

const HDR: &str = "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\n\
    COUNT 1 1 1 1\nWIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA binary\n";

fn pcd(header: &str, vals: &[f32]) -> Vec<u8> {
    let mut b = header.as_bytes().to_vec();
    b.extend(vals.iter().flat_map(|v| v.to_le_bytes()));
    b
}

#[test]
fn reads_real_lidar_pair() {
    let dir = data_dir().join("real/lidar-urban-pair");
    let src = read_cloud(dir.join("source.pcd")).unwrap();
    let tgt = read_cloud(dir.join("target.pcd")).unwrap();
    assert_eq!((src.len(), tgt.len()), (69792, 69088));
    // numpy: first record [4.0451093e-03 2.5751946e+00 -1.5272174e+00 70]
    assert_eq!(src.points[0], [4.0451093e-03, 2.5751946, -1.5272174]);
    let (lo, hi) = src.bounds().unwrap();
    // numpy: min y -52.00114, max x 18.479933
    assert_eq!((lo[1], hi[0]), (-52.00114, 18.479933));
}

#[test]
fn binary_mixed_fields_and_ascii_with_counts() {
    let d = tmp();
    // Fields: intensity u8, normal 3 x f32, z f64, x f32, y i16.
    let h = "VERSION .7\nFIELDS intensity normal z x y\nSIZE 1 4 8 4 2\nTYPE U F F F I\n\
        COUNT 1 3 1 1 1\nWIDTH 1\nHEIGHT 2\nDATA binary\n";
    let mut b = h.as_bytes().to_vec();
    for (x, y, z) in [(1.5f32, -2i16, 3.25f64), (4.0, 5, -6.0)] {
        b.push(9);
        b.extend([0f32; 3].iter().flat_map(|v| v.to_le_bytes()));
        b.extend(z.to_le_bytes());
        b.extend(x.to_le_bytes());
        b.extend(y.to_le_bytes());
    }
    let p = put(&d, "m.pcd", &b);
    assert_eq!(
        read_cloud(&p).unwrap().points,
        vec![[1.5, -2.0, 3.25], [4.0, 5.0, -6.0]]
    );
    let a =
        "FIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n\
        1 2 3 4278190080\n-1e-1 0 5 0\n";
    let p = put(&d, "a.pcd", a.as_bytes());
    assert_eq!(
        read_cloud(&p).unwrap().points,
        vec![[1.0, 2.0, 3.0], [-0.1, 0.0, 5.0]]
    );
    let p = put(
        &d,
        "few.pcd",
        a.replace("POINTS 2", "POINTS 3")
            .replace("WIDTH 2", "WIDTH 3")
            .as_bytes(),
    );
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::TooFewRows {
            line: 9,
            expected: 3,
            found: 2,
            ..
        }
    ));
    let p = put(&d, "nan.pcd", a.replace("-1e-1", "nan").as_bytes());
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::NonFinite { index: 1, .. }
    ));
}

#[test]
fn truncated_lying_and_absurd() {
    let d = tmp();
    let full = pcd(HDR, &[1.0; 12]);
    let start = HDR.len() as u64;
    assert_eq!(read_cloud(put(&d, "ok.pcd", &full)).unwrap().len(), 3);
    let p = put(&d, "t.pcd", &full[..full.len() - 1]);
    match read_cloud(&p).unwrap_err() {
        ScanError::Truncated {
            offset,
            needed,
            available,
            ..
        } => assert_eq!((offset, needed, available), (start, 48, 47)),
        e => panic!("{e}"),
    }
    let lie = HDR
        .replace("WIDTH 3", "WIDTH 300000")
        .replace("POINTS 3", "POINTS 300000");
    let p = put(&d, "lie.pcd", &pcd(&lie, &[1.0; 12]));
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::Truncated {
            needed: 4_800_000,
            available: 48,
            ..
        }
    ));
    let absurd = HDR.replace("POINTS 3", "POINTS 1000000000000000000");
    let p = put(&d, "abs.pcd", &pcd(&absurd, &[1.0; 12]));
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::AbsurdCount {
            at: Pos::Line(10),
            ..
        }
    ));
    let mism = HDR.replace("POINTS 3", "POINTS 4");
    let p = put(&d, "mism.pcd", &pcd(&mism, &[1.0; 16]));
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::BadHeader { .. }
    ));
    let zero = HDR
        .replace("POINTS 3", "POINTS 0")
        .replace("WIDTH 3", "WIDTH 0");
    let p = put(&d, "zero.pcd", &pcd(&zero, &[]));
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::NoPoints { .. }
    ));
    let mut v = [1.0f32; 12];
    v[9] = f32::NAN; // point 2, x
    let p = put(&d, "nan.pcd", &pcd(HDR, &v));
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::NonFinite { index: 2, .. }
    ));
}

#[test]
fn refused_headers() {
    let d = tmp();
    let p = put(
        &d,
        "ty.pcd",
        &pcd(&HDR.replace("TYPE F F F F", "TYPE F F F Q"), &[0.0; 12]),
    );
    match read_cloud(&p).unwrap_err() {
        ScanError::UnknownType { at, ty, .. } => {
            assert_eq!((at, ty.as_str()), (Pos::Line(5), "Q with SIZE 4"))
        }
        e => panic!("{e}"),
    }
    let p = put(&d, "h.pcd", HDR.replace("DATA binary\n", "").as_bytes());
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::HeaderUnterminated {
            at: Pos::Line(11),
            ..
        }
    ));
    let p = put(
        &d,
        "noz.pcd",
        &pcd(&HDR.replace("x y z", "x y w"), &[0.0; 12]),
    );
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::BadHeader { .. }
    ));
    let p = put(
        &d,
        "len.pcd",
        &pcd(&HDR.replace("SIZE 4 4 4 4", "SIZE 4 4 4"), &[0.0; 12]),
    );
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::BadHeader {
            at: Pos::Line(11),
            ..
        }
    ));
    let p = put(
        &d,
        "key.pcd",
        &pcd(&HDR.replace("VERSION", "VERSON"), &[0.0; 12]),
    );
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::BadHeader {
            at: Pos::Line(2),
            ..
        }
    ));
}

#[test]
fn velodyne_round_trip_and_broken() {
    let d = tmp();
    let cloud = PointCloud::new(vec![[1.0, 2.0, 3.0], [-4.0, 5.5, 0.0]]);
    let p = d.path().join("000000.bin");
    write_velodyne(&p, &cloud, Some(&[0.5, 0.25])).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    assert_eq!(bytes.len(), 32);
    assert_eq!(&bytes[28..32], &0.25f32.to_le_bytes());
    assert_eq!(read_cloud(&p).unwrap(), cloud);
    let p = put(&d, "cut.bin", &bytes[..21]);
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::Truncated {
            offset: 16,
            needed: 16,
            available: 5,
            ..
        }
    ));
    let p = put(&d, "empty.bin", &[]);
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::NoPoints { .. }
    ));
    let mut nan = bytes.clone();
    nan[20..24].copy_from_slice(&f32::NAN.to_le_bytes());
    let p = put(&d, "nan.bin", &nan);
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::NonFinite { index: 1, .. }
    ));
}
