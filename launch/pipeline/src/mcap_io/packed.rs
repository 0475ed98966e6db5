//! Points packed in a byte buffer: fixed-size records (`stride` bytes, rows of `row_step`
//! bytes for organised clouds) with x / y / z at given offsets and numeric types. Shared by
//! `foxglove.PointCloud` (little endian, one row) and ROS 2 `sensor_msgs/PointCloud2`.

pub use d3former_common::io::Scalar;

/// Where x, y and z are in each point record.
#[derive(Clone, Copy, Debug)]
pub struct Layout {
    pub xyz: [(usize, Scalar); 3],
    pub point_step: usize,
    /// Points per row and rows (1 row for unorganised clouds).
    pub width: usize,
    pub height: usize,
    pub row_step: usize,
    pub big_endian: bool,
}

/// Decodes every point; `Err` says what does not fit the buffer.
///
/// # Shapes
/// Returns `[height * width]` points, row by row.
pub fn decode(layout: &Layout, data: &[u8]) -> Result<Vec<[f64; 3]>, String> {
    let l = layout;
    for (name, (off, num)) in ["x", "y", "z"].iter().zip(l.xyz) {
        if off + num.size() > l.point_step {
            return Err(format!(
                "field {name} at offset {off} ({} bytes) lies outside the {}-byte point",
                num.size(),
                l.point_step
            ));
        }
    }
    if l.width > 0
        && l.point_step
            .checked_mul(l.width)
            .is_none_or(|w| w > l.row_step)
    {
        return Err(format!(
            "row_step {} is shorter than width {} x point_step {}",
            l.row_step, l.width, l.point_step
        ));
    }
    let needed = match l.height {
        0 => Some(0),
        h => l
            .row_step
            .checked_mul(h - 1)
            .and_then(|v| v.checked_add(l.point_step.checked_mul(l.width)?)),
    };
    let needed = needed.ok_or_else(|| "the declared size overflows".to_string())?;
    if needed > data.len() {
        return Err(format!(
            "{} x {} points need {needed} data bytes, the message has {}",
            l.height,
            l.width,
            data.len()
        ));
    }
    let mut out = Vec::with_capacity(l.width * l.height);
    for r in 0..l.height {
        for c in 0..l.width {
            let base = r * l.row_step + c * l.point_step;
            let get = |(off, num): (usize, Scalar)| num.get(data, base + off, l.big_endian);
            out.push([get(l.xyz[0]), get(l.xyz[1]), get(l.xyz[2])]);
        }
    }
    Ok(out)
}
