use super::{cloud_err, data_dir, put, tmp};
use crate::io::*;
use crate::PointCloud;

fn le(vals: &[f32]) -> Vec<u8> {
    vals.iter().flat_map(|v| v.to_le_bytes()).collect()
}

fn ply(header_body: &str, data: &[u8]) -> Vec<u8> {
    let mut b = format!("ply\n{header_body}end_header\n").into_bytes();
    b.extend_from_slice(data);
    b
}

const XYZ_LE: &str = "format binary_little_endian 1.0\nelement vertex 3\n\
    property float x\nproperty float y\nproperty float z\n";

#[test]
fn reads_kpconv_kernel_binary_double() {
    let c = read_cloud(data_dir().join("kpconv/k_015_center_3D.ply")).unwrap();
    assert_eq!(c.len(), 15);
    assert_eq!(c.points[0], [0.0, 0.0, 0.0]);
    for p in &c.points[1..] {
        let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        assert!((0.65..0.67).contains(&r), "radius {r}");
    }
    // numpy: v[1] = [-0.49820612 0.41826797 0.11736718]
    assert!((c.points[1][0] + 0.498_206_1).abs() < 1e-6);
}

#[test]
fn writes_and_reads_back_plain_and_coloured() {
    let d = tmp();
    let cloud = PointCloud::new(vec![[1.0, 2.0, 3.0], [-4.5, 0.0, 1e-4]]);
    let p = d.path().join("a.ply");
    write_ply(&p, &cloud).unwrap();
    assert_eq!(read_cloud(&p).unwrap(), cloud);
    let q = d.path().join("b.PLY");
    write_ply_rgb(&q, &cloud, &[[255, 0, 0], [0, 255, 7]]).unwrap();
    assert_eq!(read_cloud(&q).unwrap(), cloud);
    let len = std::fs::metadata(&q).unwrap().len() as usize;
    assert!(std::fs::read(&q).unwrap()[len - 3..] == [0, 255, 7]);
    assert_err!(write_ply_rgb(&q, &cloud, &[[0; 3]]).unwrap_err(), BadInput);
}

#[test]
fn ascii_with_other_properties_elements_and_lists() {
    let d = tmp();
    let text = "ply\r\nformat ascii 1.0\r\ncomment hi\r\nelement camera 1\r\nproperty list uchar int ids\r\n\
        property float64 f\r\nelement vertex 2\r\nproperty uint8 red\r\nproperty double z\r\n\
        property list uint8 float32 feats\r\nproperty float y\r\nproperty float x\r\n\
        element face 1\r\nproperty list uchar int vertex_indices\r\nend_header\r\n\
        3 1 2 3 0.5\r\n255 3.0 2 9 9 2.0 1.0\r\n7 -6 0 -5 4\r\n3 0 1 1\r\n";
    let p = put(&d, "a.ply", text.as_bytes());
    assert_eq!(
        read_cloud(&p).unwrap().points,
        vec![[1.0, 2.0, 3.0], [4.0, -5.0, -6.0]]
    );
}

#[test]
fn binary_big_endian_with_lists_and_leading_element() {
    let d = tmp();
    let mut data = vec![2u8, 0, 0, 0, 1, 0, 0, 0, 2]; // element `meta`: list uchar int32 with 2 items
    for (pt, extra) in [([1.0f32, 2.0, 3.0], 1u8), ([4.0, 5.0, 6.0], 0)] {
        data.push(extra); // list count, then `extra` int16 items
        data.extend(std::iter::repeat_n([0xAB, 0xCD], extra as usize).flatten());
        for v in pt {
            data.extend_from_slice(&v.to_be_bytes());
        }
    }
    let h = "format binary_big_endian 1.0\nelement meta 1\nproperty list uchar int32 m\n\
        element vertex 2\nproperty list uint8 short s\nproperty float x\nproperty float y\nproperty float z\n";
    let p = put(&d, "be.ply", &ply(h, &data));
    assert_eq!(
        read_cloud(&p).unwrap().points,
        vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
    );
    // Cut inside the second vertex's list-walked row.
    let full = ply(h, &data);
    let cut = &full[..full.len() - 2];
    assert_err!(cloud_err(&d, "cut.ply", cut), Truncated, needed: 4, available: 2);
}

#[test]
fn truncated_and_lying_counts() {
    let d = tmp();
    let full = ply(XYZ_LE, &le(&[0.0; 9]));
    let start = (full.len() - 36) as u64;
    let cut = &full[..full.len() - 6];
    assert_err!(
        cloud_err(&d, "t.ply", cut),
        Truncated, offset: start, needed: 36, available: 30
    );
    // A header count the bytes cannot hold, then one no file can hold.
    let with_count = |n: &str| ply(&XYZ_LE.replace("vertex 3", n), &le(&[0.0; 9]));
    assert_err!(
        cloud_err(&d, "lie.ply", &with_count("vertex 4000000000")),
        Truncated, needed: 48_000_000_000, available: 36
    );
    assert_err!(
        cloud_err(&d, "absurd.ply", &with_count("vertex 1000000000000000000")),
        AbsurdCount, at: Pos::Line(3), count: 1_000_000_000_000_000_000
    );
    let ascii = "ply\nformat ascii 1.0\nelement vertex 1000000000\nproperty float x\n\
        property float y\nproperty float z\nend_header\n1 2 3\n4 5\n";
    assert_err!(
        cloud_err(&d, "a.ply", ascii.as_bytes()),
        TooFewRows, line: 9, expected: 1_000_000_000, found: 1
    );
}

#[test]
fn broken_headers() {
    let d = tmp();
    let noend = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n";
    assert_err!(cloud_err(&d, "noend.ply", noend), HeaderUnterminated, at: Pos::Line(5));
    let mut huge = b"ply\nformat ascii 1.0\n".to_vec();
    huge.extend(
        std::iter::repeat_n(b"comment padding padding padding\n".iter().copied(), 3000).flatten(),
    );
    assert_err!(cloud_err(&d, "huge.ply", &huge), HeaderTooLarge, limit: 65536);
    // XYZ_LE with one property line changed.
    let edit = |from: &str, to: &str| ply(&XYZ_LE.replace(from, to), &le(&[0.0; 9]));
    assert_err!(
        cloud_err(&d, "ty.ply", &edit("float y", "float128 y")),
        UnknownType, at: Pos::Line(5), ty: "float128"
    );
    let noz = edit("float z", "float w");
    assert_err!(cloud_err(&d, "noz.ply", &noz), BadHeader, at: Pos::Line(3));
    let listx = ply(
        &XYZ_LE.replace("property float x", "property list uchar float x"),
        &[],
    );
    assert_err!(cloud_err(&d, "lx.ply", &listx), Unsupported, at: Pos::Line(4));
    let magic = b"plx\nformat ascii 1.0\nend_header\n";
    assert_err!(cloud_err(&d, "magic.ply", magic), BadHeader, at: Pos::Line(1));
    assert_err!(cloud_err(&d, "x.obj", b"v 1 2 3\n"), UnknownExtension);
    let p = d.path().join("missing.ply");
    assert_err!(read_cloud(&p).unwrap_err(), Io);
}

#[test]
fn nan_zero_points_bad_tokens() {
    let d = tmp();
    let nan = ply(
        XYZ_LE,
        &le(&[0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 2.0, f32::INFINITY, 2.0]),
    );
    assert_err!(cloud_err(&d, "nan.ply", &nan), NonFinite, index: 2);
    let zero = ply(&XYZ_LE.replace("vertex 3", "vertex 0"), &[]);
    assert_err!(cloud_err(&d, "zero.ply", &zero), NoPoints);
    let ascii = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
        property float z\nend_header\n1 2 3\n4 five 6\n";
    assert_err!(
        cloud_err(&d, "tok.ply", ascii.as_bytes()),
        BadNumber, line: 9, token: "five"
    );
    let nan = ascii.replace("five", "nan");
    assert_err!(cloud_err(&d, "nan.ply", nan.as_bytes()), NonFinite, index: 1);
}
