use super::{cloud_err, data_dir, put, tmp};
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
    let few = a
        .replace("POINTS 2", "POINTS 3")
        .replace("WIDTH 2", "WIDTH 3");
    assert_err!(
        cloud_err(&d, "few.pcd", few.as_bytes()),
        TooFewRows, line: 9, expected: 3, found: 2
    );
    let nan = a.replace("-1e-1", "nan");
    assert_err!(cloud_err(&d, "nan.pcd", nan.as_bytes()), NonFinite, index: 1);
}

#[test]
fn truncated_lying_and_absurd() {
    let d = tmp();
    let full = pcd(HDR, &[1.0; 12]);
    let start = HDR.len() as u64;
    assert_eq!(read_cloud(put(&d, "ok.pcd", &full)).unwrap().len(), 3);
    let cut = &full[..full.len() - 1];
    assert_err!(
        cloud_err(&d, "t.pcd", cut),
        Truncated, offset: start, needed: 48, available: 47
    );
    let lie = HDR
        .replace("WIDTH 3", "WIDTH 300000")
        .replace("POINTS 3", "POINTS 300000");
    let lie = pcd(&lie, &[1.0; 12]);
    assert_err!(cloud_err(&d, "lie.pcd", &lie), Truncated, needed: 4_800_000, available: 48);
    let absurd = pcd(
        &HDR.replace("POINTS 3", "POINTS 1000000000000000000"),
        &[1.0; 12],
    );
    assert_err!(cloud_err(&d, "abs.pcd", &absurd), AbsurdCount, at: Pos::Line(10));
    let mism = pcd(&HDR.replace("POINTS 3", "POINTS 4"), &[1.0; 16]);
    assert_err!(cloud_err(&d, "mism.pcd", &mism), BadHeader);
    let zero = HDR
        .replace("POINTS 3", "POINTS 0")
        .replace("WIDTH 3", "WIDTH 0");
    assert_err!(cloud_err(&d, "zero.pcd", &pcd(&zero, &[])), NoPoints);
    let mut v = [1.0f32; 12];
    v[9] = f32::NAN; // point 2, x
    assert_err!(cloud_err(&d, "nan.pcd", &pcd(HDR, &v)), NonFinite, index: 2);
}

#[test]
fn refused_headers() {
    let d = tmp();
    // HDR with one header line changed, over three zero points.
    let edit = |from: &str, to: &str| pcd(&HDR.replace(from, to), &[0.0; 12]);
    assert_err!(
        cloud_err(&d, "ty.pcd", &edit("TYPE F F F F", "TYPE F F F Q")),
        UnknownType, at: Pos::Line(5), ty: "Q with SIZE 4"
    );
    let no_data = HDR.replace("DATA binary\n", "");
    assert_err!(
        cloud_err(&d, "h.pcd", no_data.as_bytes()),
        HeaderUnterminated, at: Pos::Line(11)
    );
    assert_err!(cloud_err(&d, "noz.pcd", &edit("x y z", "x y w")), BadHeader);
    let len = edit("SIZE 4 4 4 4", "SIZE 4 4 4");
    assert_err!(cloud_err(&d, "len.pcd", &len), BadHeader, at: Pos::Line(11));
    let key = edit("VERSION", "VERSON");
    assert_err!(cloud_err(&d, "key.pcd", &key), BadHeader, at: Pos::Line(2));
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
    assert_err!(
        cloud_err(&d, "cut.bin", &bytes[..21]),
        Truncated, offset: 16, needed: 16, available: 5
    );
    assert_err!(cloud_err(&d, "empty.bin", &[]), NoPoints);
    let mut nan = bytes.clone();
    nan[20..24].copy_from_slice(&f32::NAN.to_le_bytes());
    assert_err!(cloud_err(&d, "nan.bin", &nan), NonFinite, index: 1);
}
