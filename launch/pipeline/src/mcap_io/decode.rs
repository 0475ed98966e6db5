//! Point-cloud messages to points: `foxglove.PointCloud` (protobuf through the `foxglove`
//! crate's prost types, or JSON) and ROS 2 `sensor_msgs/msg/PointCloud2` (CDR, read here).

use base64::Engine;
use foxglove::messages::{packed_element_field::NumericType, PointCloud as FoxCloud, Pose};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use prost::Message;
use serde_json::Value;

use super::packed::{decode, Layout, Scalar};
use super::records::ChannelInfo;

/// The schemas this reader decodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CloudKind {
    FoxgloveProtobuf,
    FoxgloveJson,
    Ros2Cdr,
}

impl CloudKind {
    pub fn of(c: &ChannelInfo) -> Option<CloudKind> {
        match (c.schema_name.as_str(), c.message_encoding.as_str()) {
            ("foxglove.PointCloud", "protobuf") => Some(CloudKind::FoxgloveProtobuf),
            ("foxglove.PointCloud", "json") => Some(CloudKind::FoxgloveJson),
            ("sensor_msgs/msg/PointCloud2", "cdr") => Some(CloudKind::Ros2Cdr),
            _ => None,
        }
    }
}

/// A decoded message: its points, in the message's frame (a foxglove cloud's `pose` applied).
/// The scan's time is the message's log time (known without decoding, so planning reads no
/// point data); header stamps and frame ids are not used.
#[derive(Clone, Debug)]
pub struct Decoded {
    pub points: Vec<[f64; 3]>,
}

pub fn decode_cloud(kind: CloudKind, data: &[u8]) -> Result<Decoded, String> {
    match kind {
        CloudKind::FoxgloveProtobuf => {
            let m = FoxCloud::decode(data).map_err(|e| format!("protobuf: {e}"))?;
            let fields: Vec<(String, u32, i32)> = m
                .fields
                .iter()
                .map(|f| (f.name.clone(), f.offset, f.r#type))
                .collect();
            foxglove_points(&fields, m.point_stride, &m.data, m.pose.as_ref())
        }
        CloudKind::FoxgloveJson => foxglove_json(data),
        CloudKind::Ros2Cdr => ros2_cdr(data),
    }
}

fn foxglove_num(t: i32) -> Result<Scalar, String> {
    Ok(
        match NumericType::try_from(t).map_err(|_| format!("unknown numeric type {t}"))? {
            NumericType::Uint8 => Scalar::U8,
            NumericType::Int8 => Scalar::I8,
            NumericType::Uint16 => Scalar::U16,
            NumericType::Int16 => Scalar::I16,
            NumericType::Uint32 => Scalar::U32,
            NumericType::Int32 => Scalar::I32,
            NumericType::Float32 => Scalar::F32,
            NumericType::Float64 => Scalar::F64,
            NumericType::Unknown => return Err("numeric type UNKNOWN".into()),
        },
    )
}

fn xyz_fields<T: Copy>(fields: &[(String, T)]) -> Result<[T; 3], String> {
    let find = |n: &str| {
        fields
            .iter()
            .find(|f| f.0 == n)
            .map(|f| f.1)
            .ok_or_else(|| format!("no {n} field"))
    };
    Ok([find("x")?, find("y")?, find("z")?])
}

fn foxglove_points(
    fields: &[(String, u32, i32)],
    stride: u32,
    data: &[u8],
    pose: Option<&Pose>,
) -> Result<Decoded, String> {
    let named: Vec<(String, (u32, i32))> = fields
        .iter()
        .map(|(n, o, t)| (n.clone(), (*o, *t)))
        .collect();
    let xyz = xyz_fields(&named)?;
    let mut spec = [(0usize, Scalar::F32); 3];
    for (s, (off, ty)) in spec.iter_mut().zip(xyz) {
        *s = (off as usize, foxglove_num(ty)?);
    }
    let stride = stride as usize;
    if stride == 0 {
        return Err("point_stride is 0".into());
    }
    if !data.len().is_multiple_of(stride) {
        return Err(format!(
            "{} data bytes are not a whole number of {stride}-byte points",
            data.len()
        ));
    }
    let width = data.len() / stride;
    let layout = Layout {
        xyz: spec,
        point_step: stride,
        width,
        height: 1,
        row_step: data.len(),
        big_endian: false,
    };
    let mut points = decode(&layout, data)?;
    if let Some(p) = pose {
        apply_pose(p, &mut points)?;
    }
    Ok(Decoded { points })
}

/// The cloud's `pose` (its origin in `frame_id`) applied to its points.
fn apply_pose(p: &Pose, points: &mut [[f64; 3]]) -> Result<(), String> {
    let t = p
        .position
        .as_ref()
        .map_or(Vector3::zeros(), |v| Vector3::new(v.x, v.y, v.z));
    let q = p.orientation.as_ref().map_or(Quaternion::identity(), |q| {
        Quaternion::new(q.w, q.x, q.y, q.z)
    });
    if q.norm() < 1e-9 || !q.norm().is_finite() {
        return Err("pose orientation is not a rotation".into());
    }
    let r = UnitQuaternion::from_quaternion(q);
    if t == Vector3::zeros() && r.angle() == 0.0 {
        return Ok(());
    }
    for pt in points {
        let v = r * Vector3::new(pt[0], pt[1], pt[2]) + t;
        *pt = [v.x, v.y, v.z];
    }
    Ok(())
}

fn foxglove_json(data: &[u8]) -> Result<Decoded, String> {
    let v: Value = serde_json::from_slice(data).map_err(|e| format!("JSON: {e}"))?;
    let u = |v: &Value, k: &str| v.get(k).and_then(Value::as_f64).unwrap_or(0.0);
    let stride = v
        .get("point_stride")
        .and_then(Value::as_u64)
        .ok_or("no point_stride")?;
    let mut fields = Vec::new();
    for f in v
        .get("fields")
        .and_then(Value::as_array)
        .ok_or("no fields")?
    {
        let name = f
            .get("name")
            .and_then(Value::as_str)
            .ok_or("field without name")?
            .to_string();
        let offset = f.get("offset").and_then(Value::as_u64).unwrap_or(0) as u32;
        let ty = match f.get("type") {
            Some(Value::Number(n)) => n.as_i64().unwrap_or(-1) as i32,
            Some(Value::String(s)) => NumericType::from_str_name(s)
                .map(|t| t as i32)
                .ok_or(format!("unknown type {s:?}"))?,
            _ => return Err(format!("field {name}: no type")),
        };
        fields.push((name, offset, ty));
    }
    let b64 = v
        .get("data")
        .and_then(Value::as_str)
        .ok_or("no data (a base64 string)")?;
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(b64)
        .map_err(|e| format!("data: base64: {e}"))?;
    let pose = v.get("pose").map(|p| {
        let pos = p.get("position").map(|q| foxglove::messages::Vector3 {
            x: u(q, "x"),
            y: u(q, "y"),
            z: u(q, "z"),
        });
        let ori = p
            .get("orientation")
            .map(|q| foxglove::messages::Quaternion {
                x: u(q, "x"),
                y: u(q, "y"),
                z: u(q, "z"),
                w: q.get("w").and_then(Value::as_f64).unwrap_or(1.0),
            });
        Pose {
            position: pos,
            orientation: ori,
        }
    });
    foxglove_points(&fields, stride as u32, &bytes, pose.as_ref())
}

/// A CDR reader: primitives aligned to their size from the start of the payload (after
/// the 4-byte encapsulation header), in the header's byte order.
struct Cdr<'a> {
    b: &'a [u8],
    pos: usize,
    big: bool,
}

impl<'a> Cdr<'a> {
    fn take(&mut self, n: usize, align: usize, what: &str) -> Result<&'a [u8], String> {
        let start = 4 + (self.pos - 4).next_multiple_of(align);
        let end = start
            .checked_add(n)
            .filter(|&e| e <= self.b.len())
            .ok_or_else(|| {
                format!(
                    "CDR ends inside {what} (needs {n} bytes at payload byte {}, message has {})",
                    start,
                    self.b.len()
                )
            })?;
        self.pos = end;
        Ok(&self.b[start..end])
    }

    fn u32(&mut self, what: &str) -> Result<u32, String> {
        let s = self.take(4, 4, what)?;
        let a = [s[0], s[1], s[2], s[3]];
        Ok(if self.big {
            u32::from_be_bytes(a)
        } else {
            u32::from_le_bytes(a)
        })
    }

    fn u8(&mut self, what: &str) -> Result<u8, String> {
        Ok(self.take(1, 1, what)?[0])
    }

    fn string(&mut self, what: &str) -> Result<String, String> {
        let n = self.u32(what)? as usize;
        let s = self.take(n, 1, what)?;
        Ok(String::from_utf8_lossy(s.strip_suffix(&[0]).unwrap_or(s)).into_owned())
    }
}

fn ros_num(t: u8) -> Result<Scalar, String> {
    Ok(match t {
        1 => Scalar::I8,
        2 => Scalar::U8,
        3 => Scalar::I16,
        4 => Scalar::U16,
        5 => Scalar::I32,
        6 => Scalar::U32,
        7 => Scalar::F32,
        8 => Scalar::F64,
        other => return Err(format!("unknown PointField datatype {other}")),
    })
}

/// Most fields a PointCloud2 may list (real ones have a handful; this bounds a lying count).
const MAX_FIELDS: u32 = 1024;

fn ros2_cdr(b: &[u8]) -> Result<Decoded, String> {
    if b.len() < 4 {
        return Err("shorter than the CDR encapsulation header".into());
    }
    let big = match b[1] {
        0 | 2 => true,
        1 | 3 => false,
        k => return Err(format!("unknown CDR encapsulation kind {k}")),
    };
    let mut c = Cdr { b, pos: 4, big };
    c.u32("header.stamp.sec")?;
    c.u32("header.stamp.nanosec")?;
    c.string("header.frame_id")?;
    let height = c.u32("height")? as usize;
    let width = c.u32("width")? as usize;
    let n_fields = c.u32("fields")?;
    if n_fields > MAX_FIELDS {
        return Err(format!("{n_fields} fields"));
    }
    let mut fields = Vec::new();
    for _ in 0..n_fields {
        let name = c.string("field name")?;
        let offset = c.u32("field offset")? as usize;
        let ty = c.u8("field datatype")?;
        let _count = c.u32("field count")?;
        fields.push((name, (offset, ty)));
    }
    let is_bigendian = c.u8("is_bigendian")? != 0;
    let point_step = c.u32("point_step")? as usize;
    let row_step = c.u32("row_step")? as usize;
    let n = c.u32("data length")? as usize;
    let data = c.take(n, 1, "data")?;
    let xyz = xyz_fields(&fields)?;
    let mut spec = [(0usize, Scalar::F32); 3];
    for (s, (off, ty)) in spec.iter_mut().zip(xyz) {
        *s = (off, ros_num(ty)?);
    }
    let layout = Layout {
        xyz: spec,
        point_step,
        width,
        height,
        row_step,
        big_endian: is_bigendian,
    };
    Ok(Decoded {
        points: decode(&layout, data)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A CDR writer for the test: the byte order of the encapsulation header, alignment
    /// from the start of the payload.
    struct W {
        b: Vec<u8>,
        big: bool,
    }

    impl W {
        fn new(big: bool) -> W {
            W {
                b: vec![0, if big { 0 } else { 1 }, 0, 0],
                big,
            }
        }
        fn align(&mut self, n: usize) {
            while !(self.b.len() - 4).is_multiple_of(n) {
                self.b.push(0);
            }
        }
        fn u32(&mut self, v: u32) {
            self.align(4);
            self.b.extend(if self.big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            });
        }
        fn u8(&mut self, v: u8) {
            self.b.push(v);
        }
        fn string(&mut self, s: &str) {
            self.u32(s.len() as u32 + 1);
            self.b.extend(s.as_bytes());
            self.b.push(0);
        }
    }

    /// A PointCloud2 of `pts` as FLOAT32 x y z (little-endian data) in a CDR of either order.
    fn pointcloud2(big: bool, pts: &[[f32; 3]], data_len: Option<usize>) -> Vec<u8> {
        let mut w = W::new(big);
        w.u32(7);
        w.u32(0);
        w.string("frame");
        w.u32(1);
        w.u32(pts.len() as u32);
        w.u32(3);
        for (i, n) in ["x", "y", "z"].iter().enumerate() {
            w.string(n);
            w.u32(4 * i as u32);
            w.u8(7);
            w.u32(1);
        }
        w.u8(0);
        w.u32(12);
        w.u32(12 * pts.len() as u32);
        let data: Vec<u8> = pts.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
        let data = &data[..data_len.unwrap_or(data.len())];
        w.u32(data.len() as u32);
        w.b.extend(data);
        w.u8(1);
        w.b
    }

    #[test]
    fn ros2_pointcloud2_in_big_and_little_endian_cdr() {
        let pts = [[1.0f32, 2.0, 3.0], [-4.0, 5.5, f32::NAN]];
        for big in [false, true] {
            let d = decode_cloud(CloudKind::Ros2Cdr, &pointcloud2(big, &pts, None)).unwrap();
            assert_eq!(d.points[0], [1.0, 2.0, 3.0], "big endian CDR: {big}");
            assert_eq!(d.points[1][..2], [-4.0, 5.5]);
            assert!(d.points[1][2].is_nan());
        }
        // Data shorter than width x point_step, and a message cut inside the header.
        let e = decode_cloud(CloudKind::Ros2Cdr, &pointcloud2(false, &pts, Some(20))).unwrap_err();
        assert!(e.contains("need 24 data bytes, the message has 20"), "{e}");
        let full = pointcloud2(true, &pts, None);
        let e = decode_cloud(CloudKind::Ros2Cdr, &full[..30]).unwrap_err();
        assert!(e.contains("CDR ends inside"), "{e}");
    }

    #[test]
    fn foxglove_json_takes_numeric_or_named_types_and_applies_the_pose() {
        let data = base64::engine::general_purpose::STANDARD
            .encode([1.0f32, 2.0, 3.0].map(f32::to_le_bytes).concat());
        for ty in [serde_json::json!(7), serde_json::json!("FLOAT32")] {
            let msg = serde_json::json!({
                "point_stride": 12,
                "fields": [{"name": "x", "offset": 0, "type": ty}, {"name": "y", "offset": 4, "type": ty}, {"name": "z", "offset": 8, "type": ty}],
                "pose": {"position": {"x": 10.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 1.0, "w": 0.0}},
                "data": data,
            });
            let d = decode_cloud(CloudKind::FoxgloveJson, msg.to_string().as_bytes()).unwrap();
            // 180 deg about z, then +10 in x: (1, 2, 3) -> (9, -2, 3).
            let p = d.points[0];
            assert!(
                (p[0] - 9.0).abs() < 1e-12
                    && (p[1] + 2.0).abs() < 1e-12
                    && (p[2] - 3.0).abs() < 1e-12,
                "{p:?}"
            );
        }
        let bad = serde_json::json!({"point_stride": 12, "fields": [{"name": "x", "offset": 10, "type": 7}, {"name": "y", "offset": 4, "type": 7}, {"name": "z", "offset": 8, "type": 7}], "data": data});
        let e = decode_cloud(CloudKind::FoxgloveJson, bad.to_string().as_bytes()).unwrap_err();
        assert!(e.contains("field x at offset 10"), "{e}");
    }
}
