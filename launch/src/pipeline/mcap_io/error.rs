//! Typed errors of MCAP input and output: each names the file and a byte offset.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum McapIoError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: byte 0: not an MCAP file (bad magic)", path.display())]
    BadMagic { path: PathBuf },
    #[error("{}: byte {offset}: truncated: {what} needs {needed} bytes, only {available} there", path.display())]
    Truncated { path: PathBuf, offset: u64, what: String, needed: u64, available: u64 },
    #[error("{}: byte {offset}: bad {what} record: {source}", path.display())]
    BadRecord {
        path: PathBuf,
        offset: u64,
        what: &'static str,
        #[source]
        source: mcap::McapError,
    },
    #[error("{}: byte {offset}: {msg}", path.display())]
    Invalid { path: PathBuf, offset: u64, msg: String },
    #[error("{}: {msg}", path.display())]
    Topics { path: PathBuf, msg: String },
    #[error("{}: writing MCAP: {source}", path.display())]
    Write {
        path: PathBuf,
        #[source]
        source: mcap::McapError,
    },
}
