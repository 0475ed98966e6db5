//! A walk over an MCAP file's records that knows where each one starts, so every error
//! names a byte offset: top-level records are framed here (opcode, u64 length, body), the
//! bodies of the records used parsed by the `mcap` crate (`parse_record`); chunks are
//! decompressed here (zstd / lz4) and their records framed the same way.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use mcap::read::parse_record;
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

/// The records that are parsed; every other one (attachments, metadata, indexes, the
/// summary) is skipped by its checked length. Besides saving work, the mcap crate's parsers
/// of some of them panic on a short body (an attachment did; the `mcap` fuzz target).
const READ: [u8; 5] = [op::SCHEMA, op::CHANNEL, op::MESSAGE, op::CHUNK, op::FOOTER];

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

/// Largest decompressed chunk accepted, and the largest ratio of decompressed to compressed
/// bytes: the mcap crate allocates a chunk's `uncompressed_size` as the header states it
/// (a lying header asked for 2^61 bytes, found by the `mcap` fuzz target). Writers chunk
/// at a few MB; point clouds do not compress 1000:1.
const MAX_CHUNK_BYTES: u64 = 1 << 31;
const MAX_CHUNK_RATIO: u64 = 1024;

/// Fails unless the chunk's stated size is possible for its compressed bytes.
fn check_chunk_size(
    path: &Path,
    at: usize,
    header: &mcap::records::ChunkHeader,
    compressed: usize,
) -> Result<(), McapIoError> {
    let size = header.uncompressed_size;
    let ok = match header.compression.as_str() {
        "" => size == compressed as u64,
        _ => size <= MAX_CHUNK_BYTES && size <= MAX_CHUNK_RATIO * (compressed as u64).max(1024),
    };
    if ok {
        return Ok(());
    }
    Err(McapIoError::Invalid {
        path: path.to_path_buf(),
        offset: at as u64,
        msg: format!(
            "chunk states {size} uncompressed bytes for {compressed} {} bytes (at most {} x and {MAX_CHUNK_BYTES} bytes)",
            if header.compression.is_empty() { "uncompressed" } else { header.compression.as_str() },
            MAX_CHUNK_RATIO
        ),
    })
}

fn chunk_error(path: &Path, at: usize, msg: String) -> McapIoError {
    McapIoError::Invalid {
        path: path.to_path_buf(),
        offset: at as u64,
        msg: format!("chunk: {msg}"),
    }
}

/// The chunk's records, decompressed here rather than by the mcap crate, whose chunk
/// reader reserves what each inner record header states (a lying one asked for 2^59
/// bytes; the `mcap` fuzz target): at most the checked `uncompressed_size` is allocated,
/// and the result must have that size and the stated CRC.
fn decompress_chunk(
    path: &Path,
    at: usize,
    header: &mcap::records::ChunkHeader,
    compressed: &[u8],
) -> Result<Vec<u8>, McapIoError> {
    use std::io::Read;
    let size = header.uncompressed_size as usize;
    let content = match header.compression.as_str() {
        "" => compressed.to_vec(),
        "zstd" => zstd::bulk::decompress(compressed, size)
            .map_err(|e| chunk_error(path, at, format!("zstd: {e}")))?,
        "lz4" => {
            let mut out = Vec::with_capacity(size);
            lz4::Decoder::new(compressed)
                .and_then(|d| d.take(size as u64 + 1).read_to_end(&mut out))
                .map_err(|e| chunk_error(path, at, format!("lz4: {e}")))?;
            out
        }
        other => {
            return Err(chunk_error(
                path,
                at,
                format!("unsupported compression {other:?}"),
            ))
        }
    };
    if content.len() != size {
        return Err(chunk_error(
            path,
            at,
            format!(
                "{} bytes decompressed, the header states {size}",
                content.len()
            ),
        ));
    }
    if header.uncompressed_crc != 0 && crc32fast::hash(&content) != header.uncompressed_crc {
        return Err(chunk_error(path, at, "uncompressed CRC mismatch".into()));
    }
    Ok(content)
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
        if !READ.contains(&opcode) {
            at += 9 + len as usize;
            continue;
        }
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
                check_chunk_size(path, at, &header, chunk.len())?;
                let content = decompress_chunk(path, at, &header, &chunk)?;
                let mut k = 0;
                while k < content.len() {
                    // Inner records: the same length check against what is there.
                    if content.len() - k < 9 {
                        return Err(chunk_error(
                            path,
                            at,
                            format!("a record header cut short at chunk byte {k}"),
                        ));
                    }
                    let opcode = content[k];
                    let len =
                        u64::from_le_bytes(content[k + 1..k + 9].try_into().expect("8 bytes"));
                    if len > (content.len() - k - 9) as u64 {
                        return Err(chunk_error(
                            path,
                            at,
                            format!(
                                "a {} record of {len} bytes at chunk byte {k}, {} there",
                                opcode_name(opcode),
                                content.len() - k - 9
                            ),
                        ));
                    }
                    if READ.contains(&opcode) {
                        let body = &content[k + 9..k + 9 + len as usize];
                        linker.add(path, at as u64, parse_record(opcode, body).map_err(bad)?)?;
                    }
                    k += 9 + len as usize;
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

#[cfg(test)]
mod tests {
    use super::*;

    fn header(size: u64, compression: &str) -> mcap::records::ChunkHeader {
        mcap::records::ChunkHeader {
            message_start_time: 0,
            message_end_time: 0,
            uncompressed_size: size,
            uncompressed_crc: 0,
            compression: compression.into(),
            compressed_size: 100,
        }
    }

    #[test]
    fn a_chunk_size_the_compressed_bytes_cannot_hold_is_refused_before_allocating() {
        let p = Path::new("x.mcap");
        assert!(check_chunk_size(p, 8, &header(100, ""), 100).is_ok());
        assert!(check_chunk_size(p, 8, &header(101, ""), 100).is_err());
        assert!(check_chunk_size(p, 8, &header(1 << 20, "zstd"), 100_000).is_ok());
        let err = check_chunk_size(p, 8, &header(1 << 61, "zstd"), 100).unwrap_err();
        assert!(err.to_string().contains("x.mcap: byte 8"), "{err}");
        assert!(check_chunk_size(p, 8, &header(1 << 32, "lz4"), 1 << 30).is_err());
    }
}
