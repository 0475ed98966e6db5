//! LAS 1.4 layered LAZ (point format 6): several chunks read back exactly, and a chunk whose
//! layer table claims more bytes than the file holds is refused before the decompressor
//! allocates them.

use std::path::Path;

use crate::io::las::las_points;
use crate::io::ScanError;

/// Points per LAZ chunk the las crate writes (laz's default).
const CHUNK: usize = 50_000;

/// A point-format-6 LAZ of `n` points on a 1 mm grid, and the points.
fn layered_laz(n: usize) -> (Vec<u8>, Vec<[f64; 3]>) {
    let mut header = ::las::Builder::from((1, 4));
    header.point_format = ::las::point::Format::new(6).unwrap();
    header.point_format.is_compressed = true;
    let t = ::las::Transform {
        scale: 0.001,
        offset: 0.0,
    };
    header.transforms = ::las::Vector { x: t, y: t, z: t };
    let mut w = ::las::Writer::new(
        std::io::Cursor::new(Vec::new()),
        header.into_header().unwrap(),
    )
    .unwrap();
    let points: Vec<[f64; 3]> = (0..n)
        .map(|i| {
            let i = i as f64;
            [
                (i % 97.0) * 0.001,
                (i % 89.0) * 0.002,
                (i / 500.0).floor() * 0.003,
            ]
        })
        .collect();
    for (k, p) in points.iter().enumerate() {
        w.write_point(::las::Point {
            x: p[0],
            y: p[1],
            z: p[2],
            gps_time: Some(k as f64),
            ..Default::default()
        })
        .unwrap();
    }
    w.close().unwrap();
    (w.into_inner().unwrap().into_inner(), points)
}

fn u32_at(data: &[u8], k: usize) -> u32 {
    u32::from_le_bytes(data[k..k + 4].try_into().unwrap())
}

/// Byte offset of the layer-size table of every chunk (raw first point: 30 bytes, then the
/// point count, then 9 sizes).
fn layer_tables(data: &[u8], chunks: usize) -> Vec<usize> {
    let start = u32_at(data, 96) as usize;
    let mut pos = start + 8;
    let mut out = Vec::new();
    for _ in 0..chunks {
        let sizes = pos + 30 + 4;
        out.push(sizes);
        let body: usize = (0..9).map(|l| u32_at(data, sizes + 4 * l) as usize).sum();
        pos = sizes + 36 + body;
    }
    out
}

#[test]
fn a_layered_laz_of_three_chunks_reads_back_exactly() {
    let (data, points) = layered_laz(2 * CHUNK + 123);
    assert_reads_back(&data, &points);
}

/// The file's points are `points`, to 1e-9 m.
fn assert_reads_back(data: &[u8], points: &[[f64; 3]]) {
    let got = las_points(Path::new("x.laz"), data).unwrap();
    assert_eq!(got.len(), points.len());
    for (g, p) in got.iter().zip(points) {
        for d in 0..3 {
            assert!((g[d] - p[d]).abs() < 1e-9, "{g:?} vs {p:?}");
        }
    }
}

/// A 2 GB lie in the first and the last layer size of the table at byte `at` (chunk
/// `chunk`) is refused with a typed error naming the chunk and the byte.
fn assert_lying_layers_refused(data: &[u8], chunk: usize, at: usize) {
    for layer in [0, 8] {
        let mut bad = data.to_vec();
        let k = at + 4 * layer;
        bad[k..k + 4].copy_from_slice(&0x7fff_ffffu32.to_le_bytes());
        let err = las_points(Path::new("x.laz"), &bad).unwrap_err();
        assert!(
            matches!(err, ScanError::BadData { .. })
                && err
                    .to_string()
                    .contains(&format!("LAZ chunk {chunk}: its layers claim"))
                && err.to_string().contains(&format!("byte {at}")),
            "chunk {chunk} layer {layer}: {err}"
        );
    }
}

#[test]
fn a_lying_layer_size_in_any_chunk_is_a_typed_error_naming_the_chunk() {
    let (data, _) = layered_laz(2 * CHUNK + 123);
    for (chunk, &at) in layer_tables(&data, 3).iter().enumerate() {
        assert_lying_layers_refused(&data, chunk, at);
    }
}

/// The same points as one point-wise stream (laszip compressor 1): no chunk-table offset
/// before the data, the compressor field of the laszip VLR set to 1.
fn point_wise(layered: &[u8]) -> Vec<u8> {
    let start = u32_at(layered, 96) as usize;
    let header_size = u16::from_le_bytes([layered[94], layered[95]]) as usize;
    // The las crate writes the laszip VLR first: 54 bytes of VLR header, then its body.
    assert_eq!(
        &layered[header_size + 2..header_size + 16],
        b"laszip encoded"
    );
    let mut out = layered[..start].to_vec();
    out[header_size + 54..header_size + 56].copy_from_slice(&1u16.to_le_bytes());
    out.extend_from_slice(&layered[start + 8..]);
    out
}

#[test]
fn a_point_wise_layered_stream_reads_back_and_its_layer_sizes_are_checked_where_they_are() {
    let (layered, points) = layered_laz(1234);
    let data = point_wise(&layered);
    assert_reads_back(&data, &points);
    // The layer sizes follow the raw first point and the point count at the very start of
    // the point data (the fuzz find `laz-point-wise-layers-1.8-gb`: looked for 8 bytes on,
    // they were not checked and the decompressor allocated 1.8 GB).
    assert_lying_layers_refused(&data, 0, u32_at(&data, 96) as usize + 30 + 4);
}
