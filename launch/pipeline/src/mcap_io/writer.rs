//! The output MCAP of a run (see the module docs of [`super`] for its channels).

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::Path;

use d3former_common::{PointCloud, Transform};
use foxglove::messages::{
    packed_element_field::NumericType, FrameTransform, PackedElementField, PointCloud as FoxCloud,
    Quaternion, Timestamp, Vector3,
};
use foxglove::Encode;
use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, WriteOptions, Writer};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion};
use prost::Message;
use serde_json::Value;

use super::error::McapIoError;

pub const TF_TOPIC: &str = "/d3former/tf";
pub const RESULTS_TOPIC: &str = "/d3former/results";
pub const TARGET_TOPIC: &str = "/d3former/target";
pub const SOURCE_TOPIC: &str = "/d3former/source_aligned";

/// The JSON schema of the results channel: the `results.jsonl` line.
const RESULT_SCHEMA: &str = r#"{"title":"d3former.PairResult","description":"One line of results.jsonl: a registered pair (T_target_source, fitness, ...) or its error","type":"object","properties":{"pair":{"type":"integer"},"scene":{"type":"string"},"target":{"type":"string"},"source":{"type":"string"},"T_target_source":{"type":"array"},"fitness":{"type":["number","null"]},"inlier_rmse_m":{"type":["number","null"]},"error":{"type":"string"}}}"#;

/// One pair of the output.
pub struct McapPair<'a> {
    /// The `results.jsonl` line.
    pub line: &'a Value,
    /// `None` for a failed pair (the line carries the error; no transform is written).
    pub transform: Option<Transform>,
    pub target_frame: &'a str,
    pub source_frame: &'a str,
    /// The source scan's time (ns): the transform's timestamp and every message's log time.
    pub stamp_ns: u64,
    /// With `--clouds`: the target and the source (in its own frame) to write.
    pub clouds: Option<(&'a PointCloud, &'a PointCloud)>,
}

/// Everything the writer needs besides the pairs.
pub struct McapOutput<'a> {
    /// Metadata record `d3former`: key -> value (run config JSON, model id, ...).
    pub metadata: BTreeMap<String, String>,
    pub with_clouds: bool,
    pub path: &'a Path,
}

fn timestamp(ns: u64) -> Timestamp {
    Timestamp::new(
        (ns / 1_000_000_000).min(u32::MAX as u64) as u32,
        (ns % 1_000_000_000) as u32,
    )
}

fn frame_transform(t: &Transform, parent: &str, child: &str, ns: u64) -> FrameTransform {
    let r = Matrix3::from_fn(|i, j| t[(i, j)]);
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    FrameTransform {
        timestamp: Some(timestamp(ns)),
        parent_frame_id: parent.to_string(),
        child_frame_id: child.to_string(),
        translation: Some(Vector3 {
            x: t[(0, 3)],
            y: t[(1, 3)],
            z: t[(2, 3)],
        }),
        rotation: Some(Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }),
    }
}

/// A float32 x y z cloud in `frame`.
fn fox_cloud(cloud: &PointCloud, frame: &str, ns: u64) -> FoxCloud {
    let field = |name: &str, offset: u32| PackedElementField {
        name: name.into(),
        offset,
        r#type: NumericType::Float32 as i32,
    };
    let mut data = Vec::with_capacity(cloud.len() * 12);
    for p in &cloud.points {
        for v in p {
            data.extend_from_slice(&v.to_le_bytes());
        }
    }
    FoxCloud {
        timestamp: Some(timestamp(ns)),
        frame_id: frame.to_string(),
        pose: None,
        point_stride: 12,
        fields: vec![field("x", 0), field("y", 4), field("z", 8)],
        data: data.into(),
    }
}

fn schema_of<T: Encode>() -> foxglove::Schema {
    T::get_schema().expect("foxglove message types have schemas")
}

/// Writes the output MCAP: chunked, zstd-compressed, with a summary and indexes.
pub fn write_results_mcap(out: &McapOutput<'_>, pairs: &[McapPair<'_>]) -> Result<(), McapIoError> {
    let path = out.path;
    let werr = |cause| McapIoError::Write {
        path: path.to_path_buf(),
        cause,
    };
    let file = std::fs::File::create(path).map_err(|cause| McapIoError::Io {
        path: path.to_path_buf(),
        cause,
    })?;
    let opts = WriteOptions::new()
        .compression(Some(Compression::Zstd))
        .library("d3former");
    let mut w: Writer<BufWriter<std::fs::File>> =
        Writer::with_options(BufWriter::new(file), opts).map_err(werr)?;
    let tf_schema = schema_of::<FrameTransform>();
    let tf_sid = w
        .add_schema(&tf_schema.name, &tf_schema.encoding, &tf_schema.data)
        .map_err(werr)?;
    let tf = w
        .add_channel(tf_sid, TF_TOPIC, "protobuf", &BTreeMap::new())
        .map_err(werr)?;
    let res_sid = w
        .add_schema(
            "d3former.PairResult",
            "jsonschema",
            RESULT_SCHEMA.as_bytes(),
        )
        .map_err(werr)?;
    let res = w
        .add_channel(res_sid, RESULTS_TOPIC, "json", &BTreeMap::new())
        .map_err(werr)?;
    let clouds = if out.with_clouds {
        let s = schema_of::<FoxCloud>();
        let sid = w.add_schema(&s.name, &s.encoding, &s.data).map_err(werr)?;
        let t = w
            .add_channel(sid, TARGET_TOPIC, "protobuf", &BTreeMap::new())
            .map_err(werr)?;
        let a = w
            .add_channel(sid, SOURCE_TOPIC, "protobuf", &BTreeMap::new())
            .map_err(werr)?;
        Some((t, a))
    } else {
        None
    };
    w.write_metadata(&Metadata {
        name: "d3former".into(),
        metadata: out.metadata.clone(),
    })
    .map_err(werr)?;
    let mut seq = BTreeMap::<u16, u32>::new();
    let mut put = |w: &mut Writer<_>, channel_id: u16, ns: u64, data: &[u8]| {
        let s = seq.entry(channel_id).or_default();
        let header = MessageHeader {
            channel_id,
            sequence: *s,
            log_time: ns,
            publish_time: ns,
        };
        *s += 1;
        w.write_to_known_channel(&header, data)
    };
    for p in pairs {
        if let Some(t) = &p.transform {
            let msg = frame_transform(t, p.target_frame, p.source_frame, p.stamp_ns);
            put(&mut w, tf, p.stamp_ns, &msg.encode_to_vec()).map_err(werr)?;
        }
        put(&mut w, res, p.stamp_ns, p.line.to_string().as_bytes()).map_err(werr)?;
        if let (Some((tc, ac)), Some((target, source)), Some(t)) = (clouds, p.clouds, &p.transform)
        {
            let tmsg = fox_cloud(target, p.target_frame, p.stamp_ns);
            put(&mut w, tc, p.stamp_ns, &tmsg.encode_to_vec()).map_err(werr)?;
            let amsg = fox_cloud(&source.transformed(t), p.target_frame, p.stamp_ns);
            put(&mut w, ac, p.stamp_ns, &amsg.encode_to_vec()).map_err(werr)?;
        }
    }
    w.finish().map_err(werr)?;
    Ok(())
}
