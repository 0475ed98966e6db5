//! MCAP in and out.
//!
//! In: every `foxglove.PointCloud` (protobuf or JSON) and ROS 2 `sensor_msgs/msg/PointCloud2`
//! (CDR) message of the chosen topics, in log-time order; [`index_mcap`] lists them without
//! decoding, [`decode_message`] turns one into a cloud (a bad message is an error for that
//! cloud only: the pairs that use it fail, the run goes on).
//!
//! Out ([`write_results_mcap`]): per pair a `foxglove.FrameTransform` on `/d3former/tf` and
//! the `results.jsonl` line on `/d3former/results` (JSON); with `--clouds` the target and the
//! aligned source as `foxglove.PointCloud` on `/d3former/target` and `/d3former/source_aligned`;
//! the run config and model id as `d3former` metadata; zstd-compressed chunks.
//!
//! Schemas come from the `foxglove` crate (its prost message types and the descriptor sets
//! that go with them) rather than hand-kept `.proto` copies: Foxglove keeps them in step with
//! the app, and one crate gives protobuf encoding, decoding and the schema bytes together.

mod decode;
mod error;
mod packed;
mod records;
mod writer;

use std::path::Path;

use anyhow::Context;
use d3former_common::io::finish_lenient;
use d3former_common::PointCloud;

pub use decode::CloudKind;
pub use error::McapIoError;
pub use records::RawMessage;
pub use writer::{write_results_mcap, McapOutput, McapPair};

/// One point-cloud message of an input MCAP (not yet decoded).
#[derive(Clone, Debug)]
pub struct CloudMessage {
    pub raw: RawMessage,
    pub kind: CloudKind,
    /// 0-based index among the messages of its topic.
    pub index_in_topic: usize,
}

impl CloudMessage {
    /// `topic/index`: the scan's name in results and its frame in the output MCAP.
    pub fn name(&self) -> String {
        format!("{}/{}", self.raw.channel.topic, self.index_in_topic)
    }

    /// Where it is, for error messages.
    pub fn describe(&self) -> String {
        format!(
            "topic {} message sequence {} (log time {} ns, record at byte {})",
            self.raw.channel.topic, self.raw.sequence, self.raw.log_time, self.raw.offset
        )
    }
}

/// The point-cloud messages of `topics` (all point-cloud topics when empty), in log-time
/// order (file order among equal times).
pub fn index_mcap(path: &Path, topics: &[String]) -> Result<Vec<CloudMessage>, McapIoError> {
    let data = std::fs::read(path).map_err(|cause| McapIoError::Io {
        path: path.to_path_buf(),
        cause,
    })?;
    let keep = |c: &records::ChannelInfo| {
        CloudKind::of(c).is_some() && (topics.is_empty() || topics.contains(&c.topic))
    };
    let (mut messages, channels) = records::read_messages(path, &data, &keep)?;
    let cloud_topics: Vec<&str> = channels
        .iter()
        .filter(|c| CloudKind::of(c).is_some())
        .map(|c| c.topic.as_str())
        .collect();
    for t in topics {
        match channels.iter().find(|c| c.topic == *t) {
            None => {
                return Err(McapIoError::Topics {
                    path: path.to_path_buf(),
                    msg: format!("no topic {t:?} (point-cloud topics: {cloud_topics:?})"),
                })
            }
            Some(c) if CloudKind::of(c).is_none() => {
                return Err(McapIoError::Topics {
                    path: path.to_path_buf(),
                    msg: format!(
                        "topic {t:?} has schema {:?} in {:?} encoding; read are foxglove.PointCloud (protobuf, json) \
                         and sensor_msgs/msg/PointCloud2 (cdr)",
                        c.schema_name, c.message_encoding
                    ),
                })
            }
            Some(_) => {}
        }
    }
    messages.sort_by_key(|m| m.log_time);
    let mut counts = std::collections::HashMap::<String, usize>::new();
    Ok(messages
        .into_iter()
        .map(|raw| {
            let kind = CloudKind::of(&raw.channel).expect("kept channels decode");
            let n = counts.entry(raw.channel.topic.clone()).or_default();
            let index_in_topic = *n;
            *n += 1;
            CloudMessage {
                raw,
                kind,
                index_in_topic,
            }
        })
        .collect())
}

/// Decodes one message into a cloud: NaN / infinite points dropped (and counted) unless
/// `strict`. The error names the file, topic, sequence and byte offset.
pub fn decode_message(
    path: &Path,
    msg: &CloudMessage,
    strict: bool,
) -> anyhow::Result<(PointCloud, usize)> {
    let what = || format!("{}: {}", path.display(), msg.describe());
    let d = decode::decode_cloud(msg.kind, &msg.raw.data)
        .map_err(anyhow::Error::msg)
        .with_context(what)?;
    finish_lenient(path, d.points, strict).with_context(what)
}
