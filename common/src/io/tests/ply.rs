use super::{data_dir, put, tmp};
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
    assert!(matches!(
        write_ply_rgb(&q, &cloud, &[[0; 3]]).unwrap_err(),
        ScanError::BadInput { .. }
    ));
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
    let p = put(&d, "cut.ply", &full[..full.len() - 2]);
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::Truncated {
            needed: 4,
            available: 2,
            ..
        }
    ));
}

#[test]
fn truncated_and_lying_counts() {
    let d = tmp();
    let full = ply(XYZ_LE, &le(&[0.0; 9]));
    let start = (full.len() - 36) as u64;
    let p = put(&d, "t.ply", &full[..full.len() - 6]);
    match read_cloud(&p).unwrap_err() {
        ScanError::Truncated {
            offset,
            needed,
            available,
            ..
        } => {
            assert_eq!((offset, needed, available), (start, 36, 30))
        }
        e => panic!("{e}"),
    }
    let lie = ply(
        &XYZ_LE.replace("vertex 3", "vertex 4000000000"),
        &le(&[0.0; 9]),
    );
    let p = put(&d, "lie.ply", &lie);
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::Truncated {
            needed: 48_000_000_000,
            available: 36,
            ..
        }
    ));
    let absurd = ply(
        &XYZ_LE.replace("vertex 3", "vertex 1000000000000000000"),
        &le(&[0.0; 9]),
    );
    let p = put(&d, "absurd.ply", &absurd);
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::AbsurdCount {
            at: Pos::Line(3),
            count: 1_000_000_000_000_000_000,
            ..
        }
    ));
    let ascii = "ply\nformat ascii 1.0\nelement vertex 1000000000\nproperty float x\n\
        property float y\nproperty float z\nend_header\n1 2 3\n4 5\n";
    let p = put(&d, "a.ply", ascii.as_bytes());
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::TooFewRows {
            line: 9,
            expected: 1_000_000_000,
            found: 1,
            ..
        }
    ));
}

#[test]
fn broken_headers() {
    let d = tmp();
    let p = put(
        &d,
        "noend.ply",
        b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n",
    );
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::HeaderUnterminated {
            at: Pos::Line(5),
            ..
        }
    ));
    let mut huge = b"ply\nformat ascii 1.0\n".to_vec();
    huge.extend(
        std::iter::repeat_n(b"comment padding padding padding\n".iter().copied(), 3000).flatten(),
    );
    let p = put(&d, "huge.ply", &huge);
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::HeaderTooLarge { limit: 65536, .. }
    ));
    let p = put(
        &d,
        "ty.ply",
        &ply(&XYZ_LE.replace("float y", "float128 y"), &le(&[0.0; 9])),
    );
    match read_cloud(&p).unwrap_err() {
        ScanError::UnknownType { at, ty, .. } => {
            assert_eq!((at, ty.as_str()), (Pos::Line(5), "float128"))
        }
        e => panic!("{e}"),
    }
    let p = put(
        &d,
        "noz.ply",
        &ply(&XYZ_LE.replace("float z", "float w"), &le(&[0.0; 9])),
    );
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::BadHeader {
            at: Pos::Line(3),
            ..
        }
    ));
    let listx = XYZ_LE.replace("property float x", "property list uchar float x");
    let p = put(&d, "lx.ply", &ply(&listx, &[]));
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::Unsupported {
            at: Pos::Line(4),
            ..
        }
    ));
    let p = put(&d, "magic.ply", b"plx\nformat ascii 1.0\nend_header\n");
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::BadHeader {
            at: Pos::Line(1),
            ..
        }
    ));
    let p = put(&d, "x.obj", b"v 1 2 3\n");
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::UnknownExtension { .. }
    ));
    let p = d.path().join("missing.ply");
    assert!(matches!(read_cloud(&p).unwrap_err(), ScanError::Io { .. }));
}

#[test]
fn nan_zero_points_bad_tokens() {
    let d = tmp();
    let p = put(
        &d,
        "nan.ply",
        &ply(
            XYZ_LE,
            &le(&[0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 2.0, f32::INFINITY, 2.0]),
        ),
    );
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::NonFinite { index: 2, .. }
    ));
    let p = put(
        &d,
        "zero.ply",
        &ply(&XYZ_LE.replace("vertex 3", "vertex 0"), &[]),
    );
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::NoPoints { .. }
    ));
    let ascii = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
        property float z\nend_header\n1 2 3\n4 five 6\n";
    let p = put(&d, "tok.ply", ascii.as_bytes());
    match read_cloud(&p).unwrap_err() {
        ScanError::BadNumber { line, token, .. } => assert_eq!((line, token.as_str()), (9, "five")),
        e => panic!("{e}"),
    }
    let p = put(&d, "nan.ply", ascii.replace("five", "nan").as_bytes());
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::NonFinite { index: 1, .. }
    ));
}
