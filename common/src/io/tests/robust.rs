//! Every prefix and many single-byte corruptions of valid files: each must give
//! `Ok` or a typed error, never a panic.

use super::{data_dir, put, tmp};
use crate::io::*;
use crate::PointCloud;
use std::path::Path;

/// The bytes as [`read_cloud`] parses a file called `name`: its extension picks the reader.
fn parse(name: &str, bytes: &[u8]) -> Result<PointCloud> {
    let strict = CloudReadOptions { strict: true };
    parse_cloud(Path::new(name), bytes, strict).map(|l| l.cloud)
}

/// Valid files of every format, named so that [`parse`] picks their reader.
fn samples() -> Vec<(&'static str, Vec<u8>)> {
    let d = tmp();
    let cloud = PointCloud::new(vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
    write_ply(&d.path().join("a.ply"), &cloud).unwrap();
    write_npy_cloud(&d.path().join("a.npy"), &cloud).unwrap();
    write_velodyne(&d.path().join("a.bin"), &cloud, None).unwrap();
    let rd = |n: &str| std::fs::read(d.path().join(n)).unwrap();
    let ascii_ply =
        b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
        property list uchar int f\nproperty float z\nend_header\n1 2 2 7 7 3\n4 5 0 6\n"
            .to_vec();
    let pcd_bin = {
        let mut b = b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA binary\n".to_vec();
        b.extend(cloud.as_flat().iter().flat_map(|v| v.to_le_bytes()));
        b
    };
    let pcd_ascii =
        b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nPOINTS 2\nDATA ascii\n1 2 3\n4 5 6\n"
            .to_vec();
    let pcd_lzf = {
        let mut b =
            b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nDATA binary_compressed\n".to_vec();
        let raw: Vec<u8> = [1f32, 4.0, 2.0, 5.0, 3.0, 6.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        b.extend_from_slice(&25u32.to_le_bytes());
        b.extend_from_slice(&24u32.to_le_bytes());
        b.push(23);
        b.extend_from_slice(&raw);
        b
    };
    let las = {
        // A LAS 1.2 file of the two points, written by the las crate's writer.
        let mut header = ::las::Builder::from((1, 2));
        header.transforms = ::las::Vector {
            x: ::las::Transform {
                scale: 0.001,
                offset: 0.0,
            },
            y: ::las::Transform {
                scale: 0.001,
                offset: 0.0,
            },
            z: ::las::Transform {
                scale: 0.001,
                offset: 0.0,
            },
        };
        let mut w = ::las::Writer::new(
            std::io::Cursor::new(Vec::new()),
            header.into_header().unwrap(),
        )
        .unwrap();
        for p in &cloud.points {
            w.write_point(::las::Point {
                x: p[0] as f64,
                y: p[1] as f64,
                z: p[2] as f64,
                ..Default::default()
            })
            .unwrap();
        }
        w.close().unwrap();
        w.into_inner().unwrap().into_inner()
    };
    vec![
        ("a.las", las),
        ("a.xyz", b"1 2 3\n4 5 6\n".to_vec()),
        ("a.pts", b"2\n1 2 3 7\n4 5 6 8\n".to_vec()),
        (
            "kpconv.ply",
            std::fs::read(data_dir().join("kpconv/k_015_center_3D.ply")).unwrap(),
        ),
        ("a.ply", rd("a.ply")),
        ("ascii.ply", ascii_ply),
        ("a.npy", rd("a.npy")),
        ("a.bin", rd("a.bin")),
        ("bin.pcd", pcd_bin),
        ("ascii.pcd", pcd_ascii),
        ("lzf.pcd", pcd_lzf),
    ]
}

fn no_panic(name: &str, what: &str, bytes: &[u8]) {
    let r = std::panic::catch_unwind(|| parse(name, bytes).map(|c| c.len()));
    assert!(r.is_ok(), "{name}: {what} panicked");
}

#[test]
fn valid_samples_parse() {
    for (name, bytes) in samples() {
        let c = parse(name, &bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(c.len() >= 2, "{name}");
    }
}

#[test]
fn every_prefix_is_an_error_not_a_panic() {
    for (name, bytes) in samples() {
        for len in 0..bytes.len() {
            no_panic(name, &format!("prefix {len}"), &bytes[..len]);
            let must_fail = match name {
                "a.bin" => len % 16 != 0, // whole records are a valid shorter scan
                "a.npy" | "a.ply" | "kpconv.ply" | "bin.pcd" | "lzf.pcd" | "a.las" => true,
                _ => false, // ASCII: a prefix can be a valid file with shorter numbers
            };
            if must_fail {
                assert!(
                    parse(name, &bytes[..len]).is_err(),
                    "{name}: prefix {len} accepted"
                );
            }
        }
    }
}

#[test]
fn byte_corruptions_never_panic() {
    for (name, bytes) in samples() {
        for i in 0..bytes.len() {
            for v in [0u8, b'0', b'9', b' ', b'\n', b'-', b'x', 0x7f, 0xff] {
                let mut b = bytes.clone();
                b[i] = v;
                no_panic(name, &format!("byte {i} = {v}"), &b);
            }
        }
    }
}

#[test]
fn gt_log_prefixes_never_panic() {
    let d = tmp();
    let text = std::fs::read(data_dir().join("real/3dmatch-benchmark-redkitchen/gt.log")).unwrap();
    let block = &text[..text
        .iter()
        .enumerate()
        .filter(|(_, &c)| c == b'\n')
        .nth(9)
        .unwrap()
        .0
        + 1];
    for len in 0..block.len() {
        let p = put(&d, "gt.log", &block[..len]);
        let r = std::panic::catch_unwind(|| read_gt_log(&p).map(|v| v.len()));
        assert!(r.is_ok(), "gt.log prefix {len} panicked");
    }
}
