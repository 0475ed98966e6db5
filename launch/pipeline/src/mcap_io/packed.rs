//! Points packed in a byte buffer: fixed-size records (`stride` bytes, rows of `row_step`
//! bytes for organised clouds) with x / y / z at given offsets and numeric types. Shared by
//! `foxglove.PointCloud` (little endian, one row) and ROS 2 `sensor_msgs/PointCloud2`.

/// Numeric types of a coordinate field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Num {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Num {
    pub fn size(self) -> usize {
        match self {
            Num::I8 | Num::U8 => 1,
            Num::I16 | Num::U16 => 2,
            Num::I32 | Num::U32 | Num::F32 => 4,
            Num::F64 => 8,
        }
    }

    fn get(self, b: &[u8], big: bool) -> f64 {
        let mut a = [0u8; 8];
        let n = self.size();
        a[..n].copy_from_slice(&b[..n]);
        if big {
            a[..n].reverse();
        }
        match self {
            Num::I8 => a[0] as i8 as f64,
            Num::U8 => a[0] as f64,
            Num::I16 => i16::from_le_bytes([a[0], a[1]]) as f64,
            Num::U16 => u16::from_le_bytes([a[0], a[1]]) as f64,
            Num::I32 => i32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            Num::U32 => u32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            Num::F32 => f32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
            Num::F64 => f64::from_le_bytes(a),
        }
    }
}

/// Where x, y and z are in each point record.
#[derive(Clone, Copy, Debug)]
pub struct Layout {
    pub xyz: [(usize, Num); 3],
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
            let get = |(off, num): (usize, Num)| num.get(&data[base + off..], l.big_endian);
            out.push([get(l.xyz[0]), get(l.xyz[1]), get(l.xyz[2])]);
        }
    }
    Ok(out)
}
