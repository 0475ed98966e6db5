use super::{cloud_err, data_dir, put, tmp};
use crate::io::*;
use crate::PointCloud;

fn header(descr: &str, fortran: &str, shape: &str) -> Vec<u8> {
    let dict = format!("{{'descr': '{descr}', 'fortran_order': {fortran}, 'shape': {shape}, }}\n");
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out
}

fn f64_body(vals: &[f64]) -> Vec<u8> {
    vals.iter().flat_map(|v| v.to_le_bytes()).collect()
}

#[test]
fn reads_real_3dmatch_fragments() {
    let dir = data_dir().join("real/3dmatch-redkitchen-0-6");
    let tgt = read_cloud(dir.join("target_cloud_bin_0.npy")).unwrap();
    let src = read_cloud(dir.join("source_cloud_bin_6.npy")).unwrap();
    assert_eq!(tgt.len(), 18977);
    assert_eq!(src.len(), 15953);
    // numpy: a[0] = [0.04799998 0.21599996 0.80000001]
    let p = tgt.points[0];
    assert!(
        (p[0] - 0.048).abs() < 1e-6 && (p[1] - 0.216).abs() < 1e-6 && (p[2] - 0.8).abs() < 1e-6
    );
    let (lo, hi) = tgt.bounds().unwrap();
    assert!((lo[0] + 1.35).abs() < 1e-5 && (hi[2] - 3.482).abs() < 1e-5);
}

#[test]
fn f32_round_trip_and_big_endian() {
    let d = tmp();
    let cloud = PointCloud::new(vec![[1.0, -2.5, 3.25], [0.0, 1e-3, 7.0]]);
    let p = d.path().join("c.npy");
    write_npy_cloud(&p, &cloud).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    assert_eq!((bytes[8] as usize + 10) % 64, 0, "header padded to 64");
    assert_eq!(read_cloud(&p).unwrap(), cloud);
    let mut be = header(">f8", "False", "(1, 3)");
    for v in [1.5f64, 2.0, -3.0] {
        be.extend_from_slice(&v.to_be_bytes());
    }
    let p = put(&d, "be.npy", &be);
    assert_eq!(read_cloud(&p).unwrap().points, vec![[1.5, 2.0, -3.0]]);
}

#[test]
fn truncated_body_names_offset() {
    let d = tmp();
    let mut b = header("<f8", "False", "(2, 3)");
    let start = b.len() as u64;
    b.extend(f64_body(&[1.0; 5])); // one value short
    assert_err!(cloud_err(&d, "t.npy", &b), Truncated, offset: start, needed: 48, available: 40);
}

#[test]
fn absurd_shape_is_refused_before_allocating() {
    let d = tmp();
    let mut b = header("<f8", "False", "(1000000000000000000, 3)");
    b.extend(f64_body(&[1.0; 3]));
    assert_err!(
        cloud_err(&d, "a.npy", &b),
        AbsurdCount, count: 3_000_000_000_000_000_000, at: Pos::Byte(10)
    );
    // Large but not absurd: checked against the file length.
    let mut b = header("<f4", "False", "(100000000, 3)");
    b.extend(f64_body(&[1.0; 3]));
    assert_err!(cloud_err(&d, "big.npy", &b), Truncated, needed: 1_200_000_000, available: 24);
}

#[test]
fn rejects_other_dtypes_shapes_and_orders() {
    let d = tmp();
    let cases = [
        ("<c8", "False", "(1, 3)", "dtype"),
        ("|b1", "False", "(1, 3)", "dtype"),
        ("<f8", "True", "(1, 3)", "fortran"),
        ("<f8", "False", "(3, 1)", "shape"),
        ("<f8", "False", "(3,)", "shape"),
    ];
    for (i, (descr, fo, shape, word)) in cases.iter().enumerate() {
        let mut b = header(descr, fo, shape);
        b.extend(f64_body(&[1.0; 3]));
        match cloud_err(&d, &format!("{i}.npy"), &b) {
            ScanError::Unsupported { what, .. } => assert!(what.contains(word), "{what}"),
            e => panic!("{e}"),
        }
    }
}

#[test]
fn nan_zero_points_and_garbage() {
    let d = tmp();
    let mut b = header("<f8", "False", "(2, 3)");
    b.extend(f64_body(&[0.0, 1.0, 2.0, 3.0, f64::NAN, 5.0]));
    assert_err!(cloud_err(&d, "nan.npy", &b), NonFinite, index: 1);
    let zero = header("<f8", "False", "(0, 3)");
    assert_err!(cloud_err(&d, "zero.npy", &zero), NoPoints);
    let junk = b"hello world, not numpy";
    assert_err!(cloud_err(&d, "junk.npy", junk), BadHeader, at: Pos::Byte(0));
    assert_err!(cloud_err(&d, "short.npy", b"\x93NU"), Truncated, offset: 0);
    let mut b = b"\x93NUMPY\x01\x00".to_vec();
    b.extend_from_slice(&60000u16.to_le_bytes());
    assert_err!(cloud_err(&d, "hdr.npy", &b), Truncated, offset: 10, needed: 60000);
}

#[test]
fn f64_array_round_trip() {
    let d = tmp();
    let p = d.path().join("m.npy");
    let vals: Vec<f64> = (0..16).map(|i| i as f64 * 0.1).collect();
    write_npy_f64(&p, &[4, 4], &vals).unwrap();
    let a = read_npy(&p).unwrap();
    assert_eq!(
        a,
        NpyArray {
            shape: vec![4, 4],
            data: vals
        }
    );
    assert_err!(write_npy_f64(&p, &[3], &[1.0]).unwrap_err(), BadInput);
}

#[test]
fn reads_n_by_k_arrays_of_every_float_and_integer_dtype_first_three_columns() {
    let d = tmp();
    // Two points of four columns: (1, -2, 3, 9) and (4, 5, -6, 9).
    let rows = [1.0f64, -2.0, 3.0, 9.0, 4.0, 5.0, -6.0, 9.0];
    let unsigned = rows.map(f64::abs);
    type Enc = fn(f64) -> Vec<u8>;
    let cases: [(&str, Enc, bool); 11] = [
        ("<f8", |v| v.to_le_bytes().to_vec(), true),
        (">f8", |v| v.to_be_bytes().to_vec(), true),
        ("<f4", |v| (v as f32).to_le_bytes().to_vec(), true),
        (">f4", |v| (v as f32).to_be_bytes().to_vec(), true),
        // binary16: 1.0 = 0x3c00; the others through their exact bit patterns.
        ("<f2", |v| half_bits(v).to_le_bytes().to_vec(), true),
        ("|i1", |v| vec![v as i8 as u8], true),
        ("<i2", |v| (v as i16).to_le_bytes().to_vec(), true),
        (">i4", |v| (v as i32).to_be_bytes().to_vec(), true),
        ("<i8", |v| (v as i64).to_le_bytes().to_vec(), true),
        ("|u1", |v| vec![v as u8], false),
        ("<u2", |v| (v as u16).to_le_bytes().to_vec(), false),
    ];
    for (descr, enc, signed) in cases {
        let mut b = header(descr, "False", "(2, 4)");
        let vals = if signed { rows } else { unsigned };
        for v in vals {
            b.extend(enc(v));
        }
        let p = put(&d, "k.npy", &b);
        let c = read_cloud(&p).unwrap_or_else(|e| panic!("{descr}: {e}"));
        let want: Vec<[f32; 3]> = vals
            .chunks(4)
            .map(|r| [r[0] as f32, r[1] as f32, r[2] as f32])
            .collect();
        assert_eq!(c.points, want, "{descr}");
    }
}

/// The binary16 bits of a small integer (exact in half precision).
fn half_bits(v: f64) -> u16 {
    if v == 0.0 {
        return 0;
    }
    let sign = if v < 0.0 { 0x8000 } else { 0 };
    let a = v.abs();
    let e = a.log2().floor() as i32;
    let frac = ((a / 2f64.powi(e) - 1.0) * 1024.0).round() as u16;
    sign | (((e + 15) as u16) << 10) | frac
}

#[test]
fn nan_rows_are_dropped_and_counted_unless_strict() {
    let d = tmp();
    let mut b = header("<f8", "False", "(3, 3)");
    b.extend(f64_body(&[
        1.0,
        2.0,
        3.0,
        f64::NAN,
        0.0,
        0.0,
        4.0,
        5.0,
        f64::INFINITY,
    ]));
    let p = put(&d, "nan.npy", &b);
    let l = read_cloud_with(&p, CloudReadOptions::default()).unwrap();
    assert_eq!(
        (l.cloud.points.clone(), l.dropped_non_finite),
        (vec![[1.0, 2.0, 3.0]], 2)
    );
    let strict = CloudReadOptions { strict: true };
    assert_err!(read_cloud_with(&p, strict).unwrap_err(), NonFinite, index: 1);
    let mut b = header("<f8", "False", "(1, 3)");
    b.extend(f64_body(&[f64::NAN, 0.0, 0.0]));
    let p = put(&d, "allnan.npy", &b);
    let lenient = CloudReadOptions::default();
    assert_err!(read_cloud_with(&p, lenient).unwrap_err(), NoPoints);
}

#[test]
fn text_clouds_read_like_open3d_and_name_the_bad_line() {
    let d = tmp();
    let p = put(&d, "a.xyz", b"# comment\n1 2 3\n\n4,5,6,0.5\n");
    assert_eq!(
        read_cloud(&p).unwrap().points,
        vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
    );
    let p = put(&d, "a.xyzn", b"1 2 3 0 0 1\n");
    assert_eq!(read_cloud(&p).unwrap().len(), 1);
    let p = put(&d, "a.txt", b"1 2 3\n");
    assert_eq!(read_cloud(&p).unwrap().len(), 1);
    let p = put(&d, "a.pts", b"2\n1 2 3 10 255 0 0\n4 5 6 11 0 255 0\n");
    assert_eq!(
        read_cloud(&p).unwrap().points,
        vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
    );
    let short = b"3\n1 2 3\n4 5 6\n";
    assert_err!(cloud_err(&d, "short.pts", short), TooFewRows, expected: 3, found: 2);
    let long = b"1\n1 2 3\n4 5 6\n";
    assert_err!(cloud_err(&d, "long.pts", long), BadHeader, at: Pos::Line(1));
    assert_err!(cloud_err(&d, "bad.xyz", b"1 2 3\n4 five 6\n"), BadNumber, line: 2);
    assert_err!(cloud_err(&d, "two.xyz", b"1 2\n"), BadNumber, line: 1);
    assert_err!(cloud_err(&d, "empty.xyz", b"# nothing\n"), NoPoints);
}
