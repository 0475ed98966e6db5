//! The one error type of scan and benchmark I/O.
//!
//! Every variant names the file and a position in it: a byte offset for binary
//! data, a 1-based line number for text, or a point / row index for values.

use std::fmt;
use std::path::{Path, PathBuf};

/// Where in a file something went wrong.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pos {
    /// Byte offset from the start of the file.
    Byte(u64),
    /// 1-based line number of a text file (or of a text header).
    Line(usize),
    /// 0-based point index, where a library decodes the bytes (LAZ, E57).
    Point(u64),
}

impl fmt::Display for Pos {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Pos::Byte(b) => write!(f, "byte {b}"),
            Pos::Line(l) => write!(f, "line {l}"),
            Pos::Point(p) => write!(f, "point {p}"),
        }
    }
}

/// Errors from reading or writing scans, transforms and benchmark layouts.
#[derive(Debug, thiserror::Error)]
pub enum ScanError {
    /// The operating system refused to open, read or write the file.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The file extension names no format this crate reads.
    #[error("{}: unsupported file extension {ext:?} (expected .ply, .pcd, .bin, .npy, .xyz, .xyzn, .pts, .txt, .las, .laz or .e57)", path.display())]
    UnknownExtension { path: PathBuf, ext: String },
    /// No end of header within `limit` bytes.
    #[error("{}: header is longer than {limit} bytes (no end of header found)", path.display())]
    HeaderTooLarge { path: PathBuf, limit: usize },
    /// The file ends inside the header (e.g. a PLY without `end_header`).
    #[error("{}: file ends at {at} inside the header (no {expected})", path.display())]
    HeaderUnterminated {
        path: PathBuf,
        at: Pos,
        expected: &'static str,
    },
    /// A header line that does not follow the format.
    #[error("{}: {at}: bad header: {msg}", path.display())]
    BadHeader { path: PathBuf, at: Pos, msg: String },
    /// A property / field type name that the format does not define.
    #[error("{}: {at}: unknown property type {ty:?}", path.display())]
    UnknownType { path: PathBuf, at: Pos, ty: String },
    /// A valid file that uses a feature this reader does not support.
    #[error("{}: {at}: unsupported: {what}", path.display())]
    Unsupported {
        path: PathBuf,
        at: Pos,
        what: String,
    },
    /// A count in the header that no real file can hold.
    #[error("{}: {at}: absurd count {count} in header", path.display())]
    AbsurdCount { path: PathBuf, at: Pos, count: u64 },
    /// Binary data shorter than the header (or record size) says.
    #[error(
        "{}: truncated: need {needed} bytes from byte {offset}, only {available} there",
        path.display()
    )]
    Truncated {
        path: PathBuf,
        offset: u64,
        needed: u64,
        available: u64,
    },
    /// Compressed data that does not decode.
    #[error("{}: byte {offset}: corrupt data: {msg}", path.display())]
    CorruptData {
        path: PathBuf,
        offset: u64,
        msg: String,
    },
    /// Text data that ends before the header's row count is reached.
    #[error("{}: line {line}: data ends after {found} of {expected} rows", path.display())]
    TooFewRows {
        path: PathBuf,
        line: usize,
        expected: u64,
        found: u64,
    },
    /// A token that is not the number it should be.
    #[error("{}: line {line}: expected {expected}, found {token:?}", path.display())]
    BadNumber {
        path: PathBuf,
        line: usize,
        expected: &'static str,
        token: String,
    },
    /// A point with a NaN or infinite coordinate (or one beyond `f32` range).
    #[error("{}: point {index}: coordinate {value} is not a finite f32", path.display())]
    NonFinite {
        path: PathBuf,
        index: usize,
        value: f64,
    },
    /// A cloud file that holds no points.
    #[error("{}: the file holds no points", path.display())]
    NoPoints { path: PathBuf },
    /// A gt.log / gt.info block with fewer matrix rows than it needs.
    #[error(
        "{}: line {line}: block `{header}` cut short: {found} of {expected} matrix rows",
        path.display()
    )]
    BlockCutShort {
        path: PathBuf,
        line: usize,
        header: String,
        expected: usize,
        found: usize,
    },
    /// A transform that is not a finite rigid motion, or a malformed transform file.
    #[error("{}: {at}: bad transform: {msg}", path.display())]
    BadTransform { path: PathBuf, at: Pos, msg: String },
    /// A benchmark folder that lacks a file or does not follow the layout.
    #[error("{}: bad benchmark layout: {msg}", path.display())]
    BadLayout { path: PathBuf, msg: String },
    /// Data a format library (las, e57) refused, at the position it was reading.
    #[error("{}: {at}: {msg}", path.display())]
    BadData { path: PathBuf, at: Pos, msg: String },
    /// Arguments to a writer that do not fit together.
    #[error("{}: cannot write: {msg}", path.display())]
    BadInput { path: PathBuf, msg: String },
}

/// Shorthand for results of this module.
pub type Result<T> = std::result::Result<T, ScanError>;

impl ScanError {
    /// Wraps an OS error with the file it concerns.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        ScanError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    /// The file this error is about.
    pub fn path(&self) -> &Path {
        match self {
            ScanError::Io { path, .. }
            | ScanError::UnknownExtension { path, .. }
            | ScanError::HeaderTooLarge { path, .. }
            | ScanError::HeaderUnterminated { path, .. }
            | ScanError::BadHeader { path, .. }
            | ScanError::UnknownType { path, .. }
            | ScanError::Unsupported { path, .. }
            | ScanError::AbsurdCount { path, .. }
            | ScanError::Truncated { path, .. }
            | ScanError::CorruptData { path, .. }
            | ScanError::TooFewRows { path, .. }
            | ScanError::BadNumber { path, .. }
            | ScanError::NonFinite { path, .. }
            | ScanError::NoPoints { path }
            | ScanError::BlockCutShort { path, .. }
            | ScanError::BadTransform { path, .. }
            | ScanError::BadLayout { path, .. }
            | ScanError::BadData { path, .. }
            | ScanError::BadInput { path, .. } => path,
        }
    }
}
