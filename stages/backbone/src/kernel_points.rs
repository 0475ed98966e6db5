//! KPConv kernel-point dispositions.
//!
//! The default is KPConv's 15-point "center" disposition in 3-D
//! (`shared/data/kpconv/k_015_center_3D.ply`: one point at the origin, 14 on a shell of
//! radius about 0.66), scaled by the convolution radius. The 45 numbers are embedded
//! below; a test checks them bit for bit against the shared file.
//!
//! GeoTransformer additionally applies a random rotation to each layer's kernel when
//! the model is created; here initialisation is deterministic (no rotation) and an
//! imported checkpoint brings its own (rotated) `kernel_points`.

#[cfg(test)]
use std::path::Path;

use crate::error::{BackboneError, Result};

/// `k_015_center_3D.ply`, unit-radius disposition, centre first.
pub const KERNEL_POINTS_15_CENTER: [[f64; 3]; 15] = [
    [0.0, 0.0, 0.0],
    [-0.4982061244651975, 0.4182679671551277, 0.1173671831925196],
    [
        -0.24123564899318725,
        -0.3421404836489065,
        -0.5115480969173494,
    ],
    [
        -0.2828808007398322,
        -0.5861426591615737,
        0.11553227719987667,
    ],
    [
        0.29054036421745955,
        -0.10093209154426704,
        -0.5850910017747533,
    ],
    [0.428200390449578, 0.39929883025634566, -0.3068181339821517],
    [
        -0.635864927863347,
        -0.08196440772765984,
        -0.16090402983021967,
    ],
    [
        -0.4318108191655937,
        -0.14729416644105348,
        0.4783095747872299,
    ],
    [-0.0446660016247351, 0.2797321413633876, 0.5972330819203726],
    [0.22552417024986607, -0.344625435411299, 0.5079465901181037],
    [
        0.6388921231157457,
        -0.16914905918114065,
        -0.011901081494663384,
    ],
    [
        -0.22552414870165857,
        0.3446254511305206,
        -0.5079465890257602,
    ],
    [0.4905466554531465, 0.26880703235056747, 0.35219206363799427],
    [
        0.25233083792271604,
        -0.5970665260439326,
        -0.12951142127628598,
    ],
    [0.03415393794300986, 0.6585834126638934, 0.04513958377027336],
];

/// The built-in disposition for `kernel_size` points, scaled by `radius`.
///
/// # Shapes
/// Returns `[kernel_size][3]`.
pub fn disposition(kernel_size: usize, radius: f64) -> Result<Vec<[f32; 3]>> {
    if kernel_size != KERNEL_POINTS_15_CENTER.len() {
        return Err(BackboneError::Config(format!(
            "only the 15-point centre disposition is built in (kernel_size {kernel_size} asked)"
        )));
    }
    Ok(KERNEL_POINTS_15_CENTER
        .iter()
        .map(|p| {
            [
                (p[0] * radius) as f32,
                (p[1] * radius) as f32,
                (p[2] * radius) as f32,
            ]
        })
        .collect())
}

/// Reads a binary little-endian PLY of `float64` (or `float32`) x, y, z vertices, as
/// KPConv writes its disposition files (the tests compare our dispositions with them).
#[cfg(test)]
pub fn read_kernel_ply(path: &Path) -> Result<Vec<[f64; 3]>> {
    let err = |msg: String| BackboneError::File {
        path: path.to_path_buf(),
        msg,
    };
    let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
    let marker = b"end_header\n";
    let body = bytes
        .windows(marker.len())
        .position(|w| w == marker)
        .ok_or_else(|| err("no end_header".into()))?
        + marker.len();
    let header = String::from_utf8_lossy(&bytes[..body]);
    if !header.starts_with("ply") || !header.contains("binary_little_endian") {
        return Err(err("not a binary little-endian PLY".into()));
    }
    let mut count = None;
    let mut width = None;
    for line in header.lines() {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["element", "vertex", n] => count = n.parse::<usize>().ok(),
            ["property", "float64" | "double", _] => width = Some(8),
            ["property", "float32" | "float", _] => width = Some(4),
            _ => {}
        }
    }
    let (count, width) = match (count, width) {
        (Some(c), Some(w)) => (c, w),
        _ => return Err(err("missing vertex count or float properties".into())),
    };
    let data = &bytes[body..];
    if data.len() < count * 3 * width {
        return Err(err(format!(
            "truncated: {} bytes for {count} vertices",
            data.len()
        )));
    }
    let value = |i: usize| -> f64 {
        let b = &data[i * width..(i + 1) * width];
        if width == 8 {
            f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]])
        } else {
            f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64
        }
    };
    Ok((0..count)
        .map(|v| [value(3 * v), value(3 * v + 1), value(3 * v + 2)])
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_disposition_equals_the_shared_file() {
        let path = Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../../shared/data/kpconv/k_015_center_3D.ply"
        ));
        let points = read_kernel_ply(path).unwrap();
        assert_eq!(points.len(), 15);
        for (a, b) in points.iter().zip(KERNEL_POINTS_15_CENTER.iter()) {
            assert_eq!(a, b);
        }
        assert_eq!(points[0], [0.0, 0.0, 0.0]);
    }

    #[test]
    fn disposition_scales_by_radius() {
        let k = disposition(15, 2.0).unwrap();
        assert_eq!(k[1][0], (KERNEL_POINTS_15_CENTER[1][0] * 2.0) as f32);
        assert!(disposition(16, 1.0).is_err());
    }
}
