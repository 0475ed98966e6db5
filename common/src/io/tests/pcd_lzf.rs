use super::{put, tmp};
use crate::io::pcd_lzf::lzf_decompress;
use crate::io::*;

/// LZF made of literal runs only (valid input for any LZF decoder).
fn lzf_literals(bytes: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    for chunk in bytes.chunks(32) {
        out.push((chunk.len() - 1) as u8);
        out.extend_from_slice(chunk);
    }
    out
}

fn compressed_pcd(points: &[[f32; 4]], tamper: impl Fn(&mut Vec<u8>)) -> Vec<u8> {
    let h = format!(
        "FIELDS x y z _ intensity\nSIZE 4 4 4 4 4\nTYPE F F F F F\nCOUNT 1 1 1 1 1\nWIDTH {n}\nHEIGHT 1\nPOINTS {n}\nDATA binary_compressed\n",
        n = points.len()
    );
    // Field-major: all x, all y, all z, all intensity (the `_` padding takes no space).
    let mut raw = Vec::new();
    for a in 0..4 {
        for p in points {
            raw.extend_from_slice(&p[a].to_le_bytes());
        }
    }
    let mut body = lzf_literals(&raw);
    tamper(&mut body);
    let mut b = h.into_bytes();
    b.extend_from_slice(&(body.len() as u32).to_le_bytes());
    b.extend_from_slice(&(raw.len() as u32).to_le_bytes());
    b.extend_from_slice(&body);
    b
}

#[test]
fn lzf_back_references() {
    // "abc" literal, then a 6-byte copy from 3 back (overlapping).
    assert_eq!(
        lzf_decompress(&[2, b'a', b'b', b'c', 4 << 5, 2], 9).unwrap(),
        b"abcabcabc"
    );
    // Long form: len field 7 + extra byte 11 -> 20 bytes, from 2 back.
    assert_eq!(
        lzf_decompress(&[1, b'a', b'b', 7 << 5, 11, 1], 22).unwrap(),
        b"ab".repeat(11)
    );
    assert_eq!(lzf_decompress(&[0, b'a', 1 << 5, 5], 4).unwrap_err().0, 2); // before the start
    assert_eq!(lzf_decompress(&[3, b'a'], 4).unwrap_err().0, 0); // literal past the end
    assert_eq!(lzf_decompress(&[0, b'a', 7 << 5], 9).unwrap_err().0, 2); // cut short
    assert!(lzf_decompress(&[2, 1, 2, 3], 2).is_err()); // longer than the header says
    assert!(lzf_decompress(&[0, 1], 2).is_err()); // shorter
}

#[test]
fn reads_binary_compressed_pcd() {
    let d = tmp();
    let pts = [
        [1.0, 2.0, 3.0, 9.0],
        [-4.0, 5.5, 6.0, 8.0],
        [7.0, 8.0, -9.25, 7.0],
    ];
    let p = put(&d, "c.pcd", &compressed_pcd(&pts, |_| {}));
    let c = read_cloud(&p).unwrap();
    assert_eq!(
        c.points,
        vec![[1.0, 2.0, 3.0], [-4.0, 5.5, 6.0], [7.0, 8.0, -9.25]]
    );
}

#[test]
fn broken_binary_compressed_pcd() {
    let d = tmp();
    let pts = [[1.0f32, 2.0, 3.0, 9.0]; 4];
    let good = compressed_pcd(&pts, |_| {});
    let start = good
        .windows(22)
        .position(|w| w == b"DATA binary_compressed")
        .unwrap()
        + 23;
    // Cut inside the compressed bytes.
    let p = put(&d, "cut.pcd", &good[..good.len() - 3]);
    assert!(
        matches!(read_cloud(&p).unwrap_err(), ScanError::Truncated { offset, .. } if offset == start as u64 + 8)
    );
    // Header's uncompressed size disagrees with POINTS x row.
    let mut lie = good.clone();
    lie[start + 4] ^= 1;
    let p = put(&d, "lie.pcd", &lie);
    assert!(
        matches!(read_cloud(&p).unwrap_err(), ScanError::CorruptData { offset, .. } if offset == start as u64 + 4)
    );
    // A back reference before the start of the output.
    let p = put(
        &d,
        "bad.pcd",
        &compressed_pcd(&pts, |b| b.splice(0..0, [1 << 5, 40]).for_each(drop)),
    );
    assert!(
        matches!(read_cloud(&p).unwrap_err(), ScanError::CorruptData { offset, .. } if offset == start as u64 + 8)
    );
    // Absurd uncompressed size for the bytes present.
    let h =
        "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 100000000\nHEIGHT 1\nDATA binary_compressed\n";
    let mut b = h.as_bytes().to_vec();
    b.extend_from_slice(&2u32.to_le_bytes());
    b.extend_from_slice(&1_200_000_000u32.to_le_bytes());
    b.extend_from_slice(&[0, 0]);
    let p = put(&d, "abs.pcd", &b);
    assert!(matches!(
        read_cloud(&p).unwrap_err(),
        ScanError::CorruptData { .. }
    ));
}
