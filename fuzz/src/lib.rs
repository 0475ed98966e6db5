//! Fuzz targets: every reader of outside input (scan formats, benchmark and transform files,
//! MCAP, the TOML / JSON configs, safetensors weights) and the tensor-message decoder.
//!
//! Each target is a function of the input bytes. It must return, with the reader's result
//! or its typed error, and never panic, hang or allocate without bound; the checks below
//! turn a broken promise of the reader into a panic, which libFuzzer reports as a crash:
//!
//! - a cloud that is read has only finite points (NaN / inf dropped, or an error when
//!   strict), and strict reading drops nothing;
//! - an error names the file (or the channel) it is about.
//!
//! libFuzzer drives [`run`] from `fuzz/libfuzzer` (`fuzz/run.sh`); `tests/fuzz_corpus.rs` (workspace root) replays
//! the committed corpus and the regression inputs in `cargo test`.

pub mod seeds;

use std::cell::RefCell;
use std::path::{Path, PathBuf};

use d3former_common::io::{self, parse_cloud, CloudReadOptions};
use d3former_msg::{blocks_as_bytes, Block64, MsgHeader, MsgView};

/// Every target, as `run` and the corpus folders name them.
pub const TARGETS: [&str; 14] = [
    "ply",
    "pcd",
    "npy",
    "velodyne",
    "las",
    "e57",
    "xyz",
    "mcap",
    "gt_files",
    "kitti_text",
    "transform",
    "configs",
    "weights",
    "msg",
];

/// Runs target `name` on `data`; `false` when there is no such target.
pub fn run(name: &str, data: &[u8]) -> bool {
    match name {
        "ply" => cloud(&["ply"], data),
        "pcd" => cloud(&["pcd"], data),
        "npy" => cloud(&["npy"], data),
        "velodyne" => cloud(&["bin"], data),
        "las" => cloud(&["las", "laz"], data),
        "e57" => cloud(&["e57"], data),
        "xyz" => cloud(&["xyz", "pts", "txt"], data),
        "mcap" => mcap(data),
        "gt_files" => gt_files(data),
        "kitti_text" => kitti_text(data),
        "transform" => transform(data),
        "configs" => configs(data),
        "weights" => weights(data),
        "msg" => msg(data),
        _ => return false,
    }
    true
}

/// Panics unless `err` (all of its chain) names `what`.
fn names(err: impl std::fmt::Display, what: &str) {
    let text = format!("{err:#}");
    assert!(
        text.contains(what),
        "an error that does not name {what:?}: {text}"
    );
}

/// The cloud readers, lenient and strict, by extension.
fn cloud(extensions: &[&str], data: &[u8]) {
    for ext in extensions {
        let path = PathBuf::from(format!("fuzz-input.{ext}"));
        let lenient = parse_cloud(&path, data, CloudReadOptions { strict: false });
        let strict = parse_cloud(&path, data, CloudReadOptions { strict: true });
        match &lenient {
            Ok(l) => {
                assert!(
                    l.cloud.points.iter().flatten().all(|v| v.is_finite()),
                    "{ext}: a non-finite point read"
                );
                if let Ok(s) = &strict {
                    assert_eq!(s.dropped_non_finite, 0, "{ext}: strict dropped points");
                    assert_eq!(s.cloud.points, l.cloud.points, "{ext}: strict != lenient");
                }
            }
            Err(e) => names(e, "fuzz-input"),
        }
        if let Err(e) = &strict {
            names(e, "fuzz-input");
        }
    }
}

thread_local! {
    /// A folder of this thread's own for the readers that take a path; removed when the
    /// thread ends (the test harness runs each test on a thread of its own).
    static SCRATCH: RefCell<Option<tempfile::TempDir>> = const { RefCell::new(None) };
}

/// Writes `data` to this thread's scratch file `name`; its path.
fn scratch(name: &str, data: &[u8]) -> PathBuf {
    SCRATCH.with(|s| {
        let mut s = s.borrow_mut();
        let dir = s.get_or_insert_with(|| {
            tempfile::Builder::new()
                .prefix("d3former-fuzz-")
                .tempdir()
                .expect("create the fuzz scratch folder")
        });
        let path = dir.path().join(name);
        std::fs::write(&path, data).expect("write the fuzz input");
        path
    })
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// The MCAP input: index, then decode every point-cloud message, lenient and strict.
fn mcap(data: &[u8]) {
    use d3former_pipeline::mcap_io::{decode_message, index_mcap};
    let path = scratch("input.mcap", data);
    let name = file_name(&path);
    match index_mcap(&path, &[]) {
        Ok(messages) => {
            for m in &messages {
                for strict in [false, true] {
                    match decode_message(&path, m, strict) {
                        Ok((cloud, _)) => assert!(
                            cloud.points.iter().flatten().all(|v| v.is_finite()),
                            "mcap: a non-finite point read"
                        ),
                        Err(e) => names(e, &name),
                    }
                }
            }
        }
        Err(e) => names(e, &name),
    }
}

/// `data` as the file `name`, through each of `readers`; an error must name the file.
fn text_readers(name: &str, data: &[u8], readers: &[fn(&Path) -> Option<String>]) {
    let path = scratch(name, data);
    for read in readers {
        if let Some(err) = read(&path) {
            names(err, name);
        }
    }
}

/// The error text of a reader's result.
fn error_of<T, E: std::fmt::Display>(r: Result<T, E>) -> Option<String> {
    r.err().map(|e| e.to_string())
}

/// `gt.log`, `gt.info` and `gt_overlap.log` (one input, the three readers).
fn gt_files(data: &[u8]) {
    text_readers(
        "gt.log",
        data,
        &[
            |p| error_of(io::read_gt_log(p)),
            |p| error_of(io::read_gt_info(p)),
            |p| error_of(io::read_gt_overlap(p)),
        ],
    );
}

/// KITTI's text files: poses, calib, the pair list.
fn kitti_text(data: &[u8]) {
    use d3former_common::io::{read_calib_tr, read_pairs, read_poses};
    text_readers(
        "poses.txt",
        data,
        &[
            |p| error_of(read_poses(p)),
            |p| error_of(read_calib_tr(p)),
            |p| error_of(read_pairs(p)),
        ],
    );
}

/// Transform files, as text and as `.npy`; a transform read is rigid.
fn transform(data: &[u8]) {
    for name in ["T.txt", "T.npy"] {
        let path = scratch(name, data);
        match io::read_transform(&path) {
            Ok(t) => assert!(t.iter().all(|v| v.is_finite()), "{name}: non-finite"),
            Err(e) => names(e, name),
        }
    }
}

/// The configs: pipeline, model, training (TOML) and the generators' (TOML and JSON).
fn configs(data: &[u8]) {
    use d3former_model::ModelConfig;
    use d3former_pipeline::PipelineConfig;
    use d3former_synth::IndoorConfig;
    use d3former_synth::OutdoorConfig;
    use d3former_train::{Layout, TrainConfig};
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = toml::from_str::<PipelineConfig>(text);
    if let Err(e) = ModelConfig::from_toml(text, "fuzz-config") {
        names(e, "fuzz-config");
    }
    let _ = TrainConfig::from_toml(text, Layout::ThreeDMatch, Path::new("fuzz-train"));
    let _ = toml::from_str::<IndoorConfig>(text);
    let _ = toml::from_str::<OutdoorConfig>(text);
    let _ = serde_json::from_str::<IndoorConfig>(text);
    let _ = serde_json::from_str::<OutdoorConfig>(text);
}

/// A safetensors weights file for the `indoor-small` preset.
fn weights(data: &[u8]) {
    use d3former_model::{read_checked_bytes, ModelConfig};
    use std::sync::OnceLock;
    static CFG: OnceLock<ModelConfig> = OnceLock::new();
    let cfg = CFG.get_or_init(|| ModelConfig::preset("indoor-small").expect("the preset"));
    if let Err(e) = read_checked_bytes(cfg, Path::new("fuzz-weights.safetensors"), data) {
        names(e, "fuzz-weights");
    }
}

/// Size of a message header in the `msg` target's input.
pub const HEADER_BYTES: usize = std::mem::size_of::<MsgHeader>();

/// A message as the `msg` target reads it: the header's bytes, then the payload's.
pub fn message_bytes(header: &MsgHeader, payload: &[Block64]) -> Vec<u8> {
    // SAFETY: `MsgHeader` is `repr(C)` of integers and arrays of `repr(C)` structs of
    // integers whose sizes add up without padding (4+4+5*8+4*4, 24-byte `StageTime`s and
    // 40-byte `TensorEntry`s), so all of its `HEADER_BYTES` bytes are initialised.
    let head = unsafe {
        std::slice::from_raw_parts((header as *const MsgHeader).cast::<u8>(), HEADER_BYTES)
    };
    let mut out = head.to_vec();
    out.extend_from_slice(blocks_as_bytes(payload));
    out
}

/// The tensor-message decoder: header, then the payload (copied to 64-byte alignment, as
/// a shared-memory payload is); every decoder runs on a message that validates.
fn msg(data: &[u8]) {
    use d3former_pipeline::codec;
    if data.len() < HEADER_BYTES {
        return;
    }
    let (head, body) = data.split_at(HEADER_BYTES);
    // SAFETY: `head` holds `HEADER_BYTES` bytes and every bit pattern is a valid
    // `MsgHeader` (integers only, no padding, see `message_bytes`); the read is unaligned.
    let header: MsgHeader = unsafe { std::ptr::read_unaligned(head.as_ptr().cast()) };
    let mut blocks = vec![Block64::default(); body.len().div_ceil(64)];
    for (b, chunk) in blocks.iter_mut().zip(body.chunks(64)) {
        b.0[..chunk.len()].copy_from_slice(chunk);
    }
    let payload = &blocks_as_bytes(&blocks)[..body.len()];
    let view = match MsgView::parse("fuzz-channel", &header, payload) {
        Ok(v) => v,
        Err(e) => return names(e, "fuzz-channel"),
    };
    let check = |r: Result<(), d3former_msg::MsgError>| {
        if let Err(e) = r {
            names(e, "fuzz-channel");
        }
    };
    check(codec::decode_cloud(&view).map(drop));
    check(codec::decode_features(&view).map(drop));
    check(codec::decode_backbone(&view).map(drop));
    check(codec::decode_fedl(&view).map(drop));
    check(codec::decode_corr(&view).map(drop));
    check(codec::decode_result(&view).map(drop));
}
