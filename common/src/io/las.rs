//! LAS / LAZ (ASPRS lidar) clouds through the `las` crate (`laz` feature for LAZ): world
//! `x y z` (scale and offset applied) of every point record.
//!
//! The crate reads what the header says and stops quietly at the end of the file, so the
//! point count is checked here: uncompressed data must hold `count x record length` bytes
//! from the header's `offset to point data` before anything is allocated, and points are
//! read in batches, so a header that lies about its count costs no more memory than the
//! file. Errors name the file and a byte offset (header, point data) or a point index (LAZ).

use std::io::Cursor;
use std::path::Path;

use super::bytes::{need, read_points, MAX_POINTS};
use super::error::{Pos, Result, ScanError};
use crate::PointCloud;

/// Smallest LAS header (versions 1.0-1.2: 227 bytes).
const MIN_HEADER: u64 = 227;
/// Most LAZ points one byte of compressed data may stand for. Real LiDAR compresses to about
/// 2-4 bytes a point, identical points to a few hundredths of a byte; above this a count is
/// a lie that would only cost memory.
const MAX_LAZ_POINTS_PER_BYTE: u64 = 1000;
/// Points decoded per batch, and the batch's most bytes: the crate sizes its buffer as
/// points x the header's record length (a 630-byte LAZ stating 65,535 points of 65,310
/// bytes asked for 4.1 GB before the first point failed; the `las` fuzz target).
const BATCH: u64 = 1 << 20;
const BATCH_BYTES: u64 = 64 << 20;

/// LAZ keeps a table of its compressed chunks: an `i64` offset at the start of the point
/// data (or, when that is -1, in the file's last 8 bytes) to `u32 version, u32 count`. The
/// laz crate allocates the count as stated (a lying one asked for 45 GB; the `las` fuzz
/// target), so it is checked here: the table lies inside the file after the point data,
/// and every chunk holds at least one byte of it. Returns the table's byte offset.
fn check_laz_chunk_table(path: &Path, data: &[u8], start: usize) -> Result<usize> {
    need(path, data, start, 8)?;
    let i64_at = |k: usize| i64::from_le_bytes(data[k..k + 8].try_into().expect("8 bytes"));
    let mut table = i64_at(start);
    if table == -1 && data.len() >= start + 16 {
        table = i64_at(data.len() - 8);
    }
    let bad = |msg: String| ScanError::BadData {
        path: path.to_path_buf(),
        at: Pos::Byte(start as u64),
        msg,
    };
    let in_file = table >= (start + 8) as i64 && table <= data.len() as i64 - 8;
    if !in_file {
        return Err(bad(format!(
            "LAZ chunk table at byte {table}, outside the file ({} bytes) after the point data",
            data.len()
        )));
    }
    let table = table as usize;
    let count = u32::from_le_bytes(data[table + 4..table + 8].try_into().expect("4 bytes")) as u64;
    if count > (table - start) as u64 {
        return Err(ScanError::AbsurdCount {
            path: path.to_path_buf(),
            at: Pos::Byte(table as u64 + 4),
            count,
        });
    }
    Ok(table)
}

/// LAZ compressor of the laszip VLR (its first `u16`): 1 is one point-wise stream with no
/// chunk table, 2 and 3 (point-wise / layered chunks) start with the table's offset.
const POINT_WISE: u16 = 1;

/// The laszip VLR (the first VLR with its user id and record id, as the las crate takes it)
/// must parse and list at least one item: the laz crate panics on an empty list when it
/// opens the points (the `las` fuzz target). Returns its compressor (`None`: no laszip VLR,
/// the las crate reports that).
fn check_laz_vlr(path: &Path, data: &[u8], header_size: usize) -> Result<Option<u16>> {
    const VLR_HEADER: usize = 54;
    let count = u32::from_le_bytes(data[100..104].try_into().expect("4 bytes")) as usize;
    let bad = |at: usize, msg: String| ScanError::BadHeader {
        path: path.to_path_buf(),
        at: Pos::Byte(at as u64),
        msg,
    };
    let mut pos = header_size;
    for _ in 0..count {
        if pos + VLR_HEADER > data.len() {
            break; // the las crate reports the cut VLR
        }
        let user_id = &data[pos + 2..pos + 18];
        let record_id = u16::from_le_bytes([data[pos + 18], data[pos + 19]]);
        let len = u16::from_le_bytes([data[pos + 20], data[pos + 21]]) as usize;
        let body = pos + VLR_HEADER;
        let is_laszip = user_id.split(|&b| b == 0).next() == Some(laz::LazVlr::USER_ID.as_bytes())
            && record_id == laz::LazVlr::RECORD_ID;
        if is_laszip {
            let end = (body + len).min(data.len());
            let vlr = laz::LazVlr::from_buffer(&data[body..end])
                .map_err(|e| bad(body, format!("laszip VLR: {e}")))?;
            if vlr.items().is_empty() {
                return Err(bad(body, "laszip VLR lists no point items".into()));
            }
            return Ok(Some(u16::from_le_bytes([data[body], data[body + 1]])));
        }
        pos = body + len;
    }
    Ok(None)
}

/// LAS 1.4's extended VLR: the las crate reads the one at `start of first EVLR` (u64 at
/// byte 235; u32 count at 243) and allocates its stated u64 length before reading it (the
/// `las` fuzz target: an allocation failure). It must end inside the file.
fn check_evlr(path: &Path, data: &[u8]) -> Result<()> {
    const EVLR_HEADER: u64 = 60;
    let start = u64::from_le_bytes(data[235..243].try_into().expect("8 bytes"));
    let count = u32::from_le_bytes(data[243..247].try_into().expect("4 bytes"));
    let file = data.len() as u64;
    if count == 0 || start.saturating_add(EVLR_HEADER) > file {
        return Ok(()); // none, or the crate's read of its header fails
    }
    let at = start as usize + 20;
    let len = u64::from_le_bytes(data[at..at + 8].try_into().expect("8 bytes"));
    if len > file - start - EVLR_HEADER {
        return Err(ScanError::BadHeader {
            path: path.to_path_buf(),
            at: Pos::Byte(at as u64),
            msg: format!(
                "extended VLR of {len} bytes, {} are left in the file",
                file - start - EVLR_HEADER
            ),
        });
    }
    Ok(())
}

/// Raw first-point bytes and byte-count layers of one item of LAS 1.4's layered
/// compression: every chunk starts with the raw first point, a `u32` point count and one
/// `u32` size per layer, then the layers. The raw size is the decompressor's own field size
/// (the item's stated size is not used by it: a Point14 stated as 126 bytes still reads 30,
/// and an OOM input relied on the difference).
fn layers_of(item: &laz::LazItem) -> Option<(usize, usize)> {
    use laz::LazItemType as T;
    match item.item_type() {
        T::Point14 => Some((30, 9)),
        T::RGB14 => Some((6, 1)),
        T::WavePacket14 => Some((29, 1)),
        T::RGBNIR14 => Some((8, 2)),
        T::Byte14(n) => Some((n as usize, n as usize)),
        _ => None,
    }
}

/// LAS 1.4's layered LAZ (point formats 6-10): the decompressor reads each chunk's layer
/// sizes and allocates them before it reads a byte of them (a 682-byte file took 2.1 GB,
/// and one of 630 bytes 2.7 GB; the `las` fuzz target). The chunks follow each other in the
/// file, so their headers are walked here, as the decompressor will meet them, and each
/// chunk's layers must fit in the rest of the file: the decompressor reads on past the
/// chunk table to the end of the file (a walk that stopped at the table let a 2.5 GB
/// extra-bytes layer through). Variable-size chunks take
/// their point counts from the chunk table, which must then cover every point (the crate
/// indexes it unchecked). A point-wise stream (`table` is `None`) is one chunk that starts
/// right at the point data, with no table offset before it (a 630-byte file took 1.8 GB
/// while its first layers were looked for 8 bytes too far on).
fn check_laz_layers(
    path: &Path,
    data: &[u8],
    (start, table): (usize, Option<usize>),
    header: &las::Header,
    count: u64,
) -> Result<()> {
    let bad = |at: usize, msg: String| ScanError::BadData {
        path: path.to_path_buf(),
        at: Pos::Byte(at as u64),
        msg,
    };
    let vlr = header
        .laz_vlr()
        .map_err(|e| bad(start, format!("LAZ description (laszip VLR): {e}")))?;
    let chunk_points: Vec<u64> =
        if let (Some(table), true) = (table, vlr.uses_variable_size_chunks()) {
            let mut src = Cursor::new(data);
            src.set_position(start as u64);
            let entries = decode_quietly(|| laz::laszip::ChunkTable::read_from(&mut src, &vlr))
                .map_err(|_| bad(table, "LAZ chunk table: the decoder failed".into()))?
                .map_err(|e| bad(table, format!("LAZ chunk table: {e}")))?;
            let points: Vec<u64> = entries.as_ref().iter().map(|c| c.point_count).collect();
            let covered = points.iter().fold(0u64, |a, &p| a.saturating_add(p));
            if covered < count {
                return Err(bad(
                    table,
                    format!("LAZ chunk table covers {covered} points, the header says {count}"),
                ));
            }
            points
        } else {
            Vec::new()
        };
    let items = vlr.items();
    let Some(fields) = items.iter().map(layers_of).collect::<Option<Vec<_>>>() else {
        return Ok(()); // point-wise compression: no layer table
    };
    let raw: usize = fields.iter().map(|f| f.0).sum();
    let layers: usize = fields.iter().map(|f| f.1).sum();
    let end = data.len();
    let first = match table {
        Some(_) => start + 8,
        None => start,
    };
    let (mut pos, mut left, mut chunk) = (first, count, 0);
    while left > 0 {
        let sizes_at = pos + raw + 4;
        if sizes_at + 4 * layers > end {
            break; // the decompressor's reads fail here, before any large allocation
        }
        let claimed: u64 = (0..layers)
            .map(|l| {
                let k = sizes_at + 4 * l;
                u32::from_le_bytes(data[k..k + 4].try_into().expect("4 bytes")) as u64
            })
            .sum();
        let body = sizes_at + 4 * layers;
        if claimed > (end - body) as u64 {
            return Err(bad(
                sizes_at,
                format!(
                    "LAZ chunk {chunk}: its layers claim {claimed} bytes, {} are left in the \
                     file",
                    end - body
                ),
            ));
        }
        pos = body + claimed as usize;
        let n = match (table, chunk_points.get(chunk)) {
            (None, _) => count,
            (_, Some(&n)) => n,
            (_, None) => vlr.chunk_size() as u64,
        };
        if n == 0 {
            break; // one chunk holds the rest
        }
        left = left.saturating_sub(n);
        chunk += 1;
    }
    Ok(())
}

thread_local! {
    /// Set while this thread decodes LAZ: a panic then is reported as a typed error, not
    /// printed.
    static QUIET_PANIC: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f`, turning a panic inside it into `Err` without a panic report.
///
/// Why: the laz crate's arithmetic decoder indexes its model tables with decoded values
/// unchecked, so damaged compressed bytes can panic inside it (an index out of bounds in
/// `ArithmeticDecoder::decode_symbol`, laz 0.13; the `las` fuzz target), and nothing short
/// of decoding tells such bytes apart. The panic hook is wrapped once, process-wide: it
/// stays silent on a thread inside this function and hands every other panic to the hook
/// it replaced (the default one, or libFuzzer's).
fn decode_quietly<T>(f: impl FnOnce() -> T) -> std::thread::Result<T> {
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET_PANIC.with(|q| q.get()) {
                previous(info);
            }
        }));
    });
    QUIET_PANIC.with(|q| q.set(true));
    let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    QUIET_PANIC.with(|q| q.set(false));
    out
}

/// Reads the points of a `.las` / `.laz` file.
pub fn read_las(path: &Path) -> Result<PointCloud> {
    read_points(path, las_points)
}

/// The world `x y z` of every point, before the finite-value checks.
pub fn las_points(path: &Path, data: &[u8]) -> Result<Vec<[f64; 3]>> {
    need(path, data, 0, MIN_HEADER)?;
    if &data[..4] != b"LASF" {
        return Err(ScanError::BadHeader {
            path: path.to_path_buf(),
            at: Pos::Byte(0),
            msg: "not a LAS file (no LASF signature)".into(),
        });
    }
    // Header size: u16 at byte 94; offset to point data: u32 at byte 96 (every version).
    let header_size = u16::from_le_bytes([data[94], data[95]]) as u64;
    need(path, data, 0, header_size)?;
    let start = u32::from_le_bytes(data[96..100].try_into().expect("4 bytes")) as usize;
    need(path, data, 0, start as u64)?;
    let compressed = data[104] & 0x80 != 0;
    // The header's point counts are checked before the crate reads them: it multiplies the
    // count by the record length unchecked (a lying count overflowed there, found by the
    // `las` fuzz target). Legacy u32 count at byte 107; LAS 1.4's u64 count at byte 247.
    let legacy = u32::from_le_bytes(data[107..111].try_into().expect("4 bytes")) as u64;
    let mut counts = vec![(107, legacy)];
    if header_size < MIN_HEADER {
        return Err(ScanError::BadHeader {
            path: path.to_path_buf(),
            at: Pos::Byte(94),
            msg: format!("header size {header_size}, at least {MIN_HEADER}"),
        });
    }
    // The crate reads LAS 1.4's fields whatever the header size says (a header size of 2
    // let a lying 1.4 count through; the `las` fuzz target).
    if (data[24], data[25]) >= (1, 4) {
        need(path, data, 0, 255)?;
        let count = u64::from_le_bytes(data[247..255].try_into().expect("8 bytes"));
        counts.push((247, count));
        check_evlr(path, data)?;
    }
    if let Some(&(at, count)) = counts.iter().find(|(_, c)| *c > MAX_POINTS) {
        return Err(ScanError::AbsurdCount {
            path: path.to_path_buf(),
            at: Pos::Byte(at),
            count,
        });
    }
    // (Some(table offset) for chunked LAZ, None for a point-wise stream) of a LAZ file.
    let laz_layout = match compressed {
        true => match check_laz_vlr(path, data, header_size as usize)? {
            Some(POINT_WISE) => Some(None),
            _ => Some(Some(check_laz_chunk_table(path, data, start)?)),
        },
        false => None,
    };
    // The LAZ reader decodes its chunk table (arithmetic coded, at the end) when it opens,
    // so opening can panic in the decoder as reading points can.
    let opened = decode_quietly(|| las::Reader::new(Cursor::new(data.to_vec())))
        .map_err(|_| "the decoder failed on the chunk table".to_string())
        .and_then(|r| r.map_err(|e| e.to_string()));
    let mut reader = opened.map_err(|e| match compressed {
        true => ScanError::BadData {
            path: path.to_path_buf(),
            at: Pos::Byte(start as u64),
            msg: format!("LAZ data (cut or damaged?): {e}"),
        },
        false => ScanError::BadHeader {
            path: path.to_path_buf(),
            at: Pos::Byte(0),
            msg: e,
        },
    })?;
    let header = reader.header().clone();
    let count = header.number_of_points();
    if count > MAX_POINTS {
        return Err(ScanError::AbsurdCount {
            path: path.to_path_buf(),
            at: Pos::Byte(107),
            count,
        });
    }
    let record = header.point_format().len() as u64;
    if !header.point_format().is_compressed {
        need(path, data, start, count.saturating_mul(record))?;
    } else if count > MAX_LAZ_POINTS_PER_BYTE * (data.len() - start) as u64 {
        // The laz decoder goes on producing points from a few bytes (a 682-byte file
        // claiming 2^32 points took > 2 GB; the `las` fuzz target).
        return Err(ScanError::AbsurdCount {
            path: path.to_path_buf(),
            at: Pos::Byte(107),
            count,
        });
    }
    if let Some(table) = laz_layout {
        check_laz_layers(path, data, (start, table), &header, count)?;
    }
    let per_batch = BATCH.min((BATCH_BYTES / record.max(1)).max(1));
    let mut out = Vec::with_capacity(count.min(per_batch) as usize);
    while (out.len() as u64) < count {
        let at = out.len() as u64;
        let bad = |msg: String| ScanError::BadData {
            path: path.to_path_buf(),
            at: Pos::Point(at),
            msg,
        };
        let batch = decode_quietly(|| reader.read_points(per_batch.min(count - at)))
            .map_err(|_| bad("LAZ data damaged: the decoder failed".into()))?
            .map_err(|e| bad(format!("LAS point data: {e}")))?;
        if batch.is_empty() {
            return Err(ScanError::Truncated {
                path: path.to_path_buf(),
                offset: start as u64,
                needed: count * record,
                available: data.len().saturating_sub(start) as u64,
            });
        }
        out.extend(
            batch
                .x()
                .zip(batch.y())
                .zip(batch.z())
                .map(|((x, y), z)| [x, y, z]),
        );
    }
    Ok(out)
}
