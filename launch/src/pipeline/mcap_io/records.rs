//! A walk over an MCAP file's records that knows where each one starts, so every error
//! names a byte offset: top-level records are framed here (opcode, u64 length, body), their
//! bodies parsed by the `mcap` crate (`parse_record`, `ChunkReader` for chunks, which also
//! decompresses zstd / lz4).

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use mcap::read::{parse_record, ChunkReader};
use mcap::records::{op, Record};

use super::error::McapIoError;

/// What a channel carries.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelInfo {
    pub topic: String,
    pub message_encoding: String,
    /// `""` for a channel without schema.
    pub schema_name: String,
    pub schema_encoding: String,
}

/// One message: where its record starts (the chunk's, for a chunked message) and its bytes.
#[derive(Clone, Debug)]
pub struct RawMessage {
    pub offset: u64,
    pub channel: Arc<ChannelInfo>,
    pub sequence: u32,
    pub log_time: u64,
    pub data: Vec<u8>,
}

struct Schema {
    name: String,
    encoding: String,
}

/// Linking schemas and channels as they appear; `keep` decides which channels' messages
/// are copied out.
struct Linker<'k> {
    schemas: HashMap<u16, Schema>,
    channels: HashMap<u16, Arc<ChannelInfo>>,
    keep: &'k dyn Fn(&ChannelInfo) -> bool,
    out: Vec<RawMessage>,
}

impl Linker<'_> {
    fn add(&mut self, path: &Path, offset: u64, record: Record<'_>) -> Result<(), McapIoError> {
        let invalid = |msg: String| McapIoError::Invalid {
            path: path.to_path_buf(),
            offset,
            msg,
        };
        match record {
            Record::Schema { header, .. } => {
                if header.id == 0 {
                    return Err(invalid("schema with id 0".into()));
                }
                self.schemas.insert(
                    header.id,
                    Schema {
                        name: header.name,
                        encoding: header.encoding,
                    },
                );
            }
            Record::Channel(c) => {
                let (schema_name, schema_encoding) = match c.schema_id {
                    0 => (String::new(), String::new()),
                    id => {
                        let s = self.schemas.get(&id).ok_or_else(|| {
                            invalid(format!(
                                "channel {} ({}) names schema {id}, not defined before it",
                                c.id, c.topic
                            ))
                        })?;
                        (s.name.clone(), s.encoding.clone())
                    }
                };
                let info = ChannelInfo {
                    topic: c.topic,
                    message_encoding: c.message_encoding,
                    schema_name,
                    schema_encoding,
                };
                self.channels.insert(c.id, Arc::new(info));
            }
            Record::Message { header, data } => {
                let channel = self.channels.get(&header.channel_id).ok_or_else(|| {
                    invalid(format!(
                        "message (sequence {}) on channel {}, not defined before it",
                        header.sequence, header.channel_id
                    ))
                })?;
                if (self.keep)(channel) {
                    self.out.push(RawMessage {
                        offset,
                        channel: channel.clone(),
                        sequence: header.sequence,
                        log_time: header.log_time,
                        data: data.into_owned(),
                    });
                }
            }
            _ => {}
        }
        Ok(())
    }
}

const MAGIC: &[u8] = b"\x89MCAP0\r\n";

fn opcode_name(opcode: u8) -> &'static str {
    match opcode {
        op::HEADER => "header",
        op::FOOTER => "footer",
        op::SCHEMA => "schema",
        op::CHANNEL => "channel",
        op::MESSAGE => "message",
        op::CHUNK => "chunk",
        op::MESSAGE_INDEX => "message index",
        op::CHUNK_INDEX => "chunk index",
        op::ATTACHMENT => "attachment",
        op::METADATA => "metadata",
        op::DATA_END => "data end",
        _ => "other",
    }
}

/// Every message of the channels `keep` accepts, in file order, with the channels of the
/// whole file (kept or not). The file must be whole: magic at both ends, a footer.
pub fn read_messages(
    path: &Path,
    data: &[u8],
    keep: &dyn Fn(&ChannelInfo) -> bool,
) -> Result<(Vec<RawMessage>, Vec<Arc<ChannelInfo>>), McapIoError> {
    let truncated = |offset: usize, what: String, needed: u64| McapIoError::Truncated {
        path: path.to_path_buf(),
        offset: offset as u64,
        what,
        needed,
        available: data.len().saturating_sub(offset) as u64,
    };
    if data.len() < MAGIC.len() {
        return Err(truncated(0, "the magic".into(), MAGIC.len() as u64));
    }
    if &data[..MAGIC.len()] != MAGIC {
        return Err(McapIoError::BadMagic {
            path: path.to_path_buf(),
        });
    }
    let mut linker = Linker {
        schemas: HashMap::new(),
        channels: HashMap::new(),
        keep,
        out: Vec::new(),
    };
    let mut at = MAGIC.len();
    loop {
        if data.len() - at < 9 {
            return Err(truncated(
                at,
                "a record header (no footer before the end of the file)".into(),
                9,
            ));
        }
        let opcode = data[at];
        let len = u64::from_le_bytes(data[at + 1..at + 9].try_into().expect("8 bytes"));
        let what = opcode_name(opcode);
        if len > (data.len() - at - 9) as u64 {
            return Err(truncated(at, format!("{what} record body"), len));
        }
        let body = &data[at + 9..at + 9 + len as usize];
        let bad = |cause| McapIoError::BadRecord {
            path: path.to_path_buf(),
            offset: at as u64,
            what,
            cause,
        };
        let record = parse_record(opcode, body).map_err(bad)?;
        match record {
            Record::Footer(_) => {
                let end = at + 9 + len as usize;
                if data.len() - end < MAGIC.len() {
                    return Err(truncated(end, "the end magic".into(), MAGIC.len() as u64));
                }
                if &data[end..end + MAGIC.len()] != MAGIC {
                    return Err(McapIoError::Invalid {
                        path: path.to_path_buf(),
                        offset: end as u64,
                        msg: "bad end magic".into(),
                    });
                }
                break;
            }
            Record::Chunk {
                header,
                data: chunk,
            } => {
                let reader = ChunkReader::new(header, &chunk).map_err(bad)?;
                for inner in reader {
                    linker.add(path, at as u64, inner.map_err(bad)?)?;
                }
            }
            other => linker.add(path, at as u64, other)?,
        }
        at += 9 + len as usize;
    }
    let mut channels: Vec<Arc<ChannelInfo>> = linker.channels.values().cloned().collect();
    channels.sort_by(|a, b| a.topic.cmp(&b.topic));
    channels.dedup_by(|a, b| a.topic == b.topic);
    Ok((linker.out, channels))
}
