//! Typed errors of MCAP input and output: each names the file and a byte offset. The
//! underlying error is part of the message (one line), not a separate cause.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum McapIoError {
    #[error("{}: {cause}", path.display())]
    Io {
        path: PathBuf,
        cause: std::io::Error,
    },
    #[error("{}: byte 0: not an MCAP file (bad magic)", path.display())]
    BadMagic { path: PathBuf },
    #[error("{}: byte {offset}: truncated: {what} needs {needed} bytes, only {available} there", path.display())]
    Truncated {
        path: PathBuf,
        offset: u64,
        what: String,
        needed: u64,
        available: u64,
    },
    #[error("{}: byte {offset}: bad {what} record: {cause}", path.display())]
    BadRecord {
        path: PathBuf,
        offset: u64,
        what: &'static str,
        cause: mcap::McapError,
    },
    #[error("{}: byte {offset}: {msg}", path.display())]
    Invalid {
        path: PathBuf,
        offset: u64,
        msg: String,
    },
    #[error("{}: {msg}", path.display())]
    Topics { path: PathBuf, msg: String },
    #[error("{}: writing MCAP: {cause}", path.display())]
    Write {
        path: PathBuf,
        cause: mcap::McapError,
    },
}
