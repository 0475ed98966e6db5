use super::{data_dir, put, tmp};
use crate::io::*;
use crate::Transform;

#[test]
fn reads_real_text_and_npy_alike() {
    let dir = data_dir().join("real/3dmatch-redkitchen-0-6");
    let a = read_transform(dir.join("T_target_source.txt")).unwrap();
    let b = read_transform(dir.join("T_target_source.npy")).unwrap();
    assert_eq!(a[(0, 0)], 0.955870957);
    assert_eq!(a[(2, 3)], 0.297113475);
    assert!((a - b).abs().max() < 1e-8);
    let l = read_transform(data_dir().join("real/lidar-urban-pair/T_target_source.txt")).unwrap();
    assert_eq!(l[(0, 3)], 0.488882);
}

#[test]
fn round_trips_and_accepts_3x4() {
    let d = tmp();
    let mut t = Transform::new_rotation(nalgebra::Vector3::new(0.1, -0.7, 0.3));
    t[(0, 3)] = 1.0 / 3.0;
    t[(2, 3)] = -12345.678;
    let p = d.path().join("t.txt");
    write_transform(&p, &t).unwrap();
    assert_eq!(read_transform(&p).unwrap(), t);
    let p = put(&d, "t34.txt", b"# pose\n1 0 0 1\n0 1 0 2\n\n0 0 1 3\n");
    let r = read_transform(&p).unwrap();
    assert_eq!((r[(1, 3)], r[(3, 3)], r[(3, 0)]), (2.0, 1.0, 0.0));
    let p = d.path().join("t.npy");
    write_npy_f64(&p, &[4, 4], t.transpose().as_slice()).unwrap(); // row-major
    assert_eq!(read_transform(&p).unwrap(), t);
}

#[test]
fn garbage_transforms_give_typed_errors() {
    let d = tmp();
    let id = "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
    let cases: [(&str, String); 7] = [
        ("garbage", "hello world\n".into()),
        ("five", id.replace("0 1 0 0", "0 1 0 0 7")),
        ("two", "1 0 0 0\n0 1 0 0\n".into()),
        ("scaled", id.replace("1 0 0 0\n", "2 0 0 0\n")),
        ("lastrow", id.replace("0 0 0 1", "0 0 1 1")),
        ("nan", id.replace("0 0 1 0", "0 0 1 nan")),
        ("mirror", id.replace("0 0 1 0", "0 0 -1 0")),
    ];
    for (name, text) in cases {
        let p = put(&d, &format!("{name}.txt"), text.as_bytes());
        let e = read_transform(&p).unwrap_err();
        let ok = match name {
            "garbage" => {
                matches!(&e, ScanError::BadNumber { line: 1, token, .. } if token == "hello")
            }
            "five" => matches!(
                e,
                ScanError::BadTransform {
                    at: Pos::Line(2),
                    ..
                }
            ),
            "two" => matches!(
                e,
                ScanError::BadTransform {
                    at: Pos::Line(2),
                    ..
                }
            ),
            _ => matches!(
                e,
                ScanError::BadTransform {
                    at: Pos::Line(1),
                    ..
                }
            ),
        };
        assert!(ok, "{name}: {e}");
    }
    let p = d.path().join("m.npy");
    write_npy_f64(&p, &[3, 3], &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]).unwrap();
    assert!(matches!(
        read_transform(&p).unwrap_err(),
        ScanError::BadTransform {
            at: Pos::Byte(0),
            ..
        }
    ));
}
