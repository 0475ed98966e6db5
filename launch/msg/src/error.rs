//! Errors of the message layer: every one names the channel, and the tensor where there is one.

use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum MsgError {
    /// The header itself is unusable (magic, kind, counts).
    #[error("channel {channel}: bad header: {reason}")]
    BadHeader { channel: String, reason: String },
    /// One row of the tensor table is inconsistent with itself or the payload.
    #[error("channel {channel}: tensor #{slot} ({tensor}): {reason}")]
    BadTensor {
        channel: String,
        slot: usize,
        tensor: String,
        reason: String,
    },
    /// A tensor the consumer needs is not in the message.
    #[error("channel {channel}: missing tensor {tensor}")]
    Missing { channel: String, tensor: String },
    /// A tensor is present but has the wrong type or shape for this consumer.
    #[error("channel {channel}: tensor {tensor}: expected {expected}, got {got}")]
    Unexpected {
        channel: String,
        tensor: String,
        expected: String,
        got: String,
    },
    /// The tensors asked for do not fit one message.
    #[error("channel {channel}: layout: {reason}")]
    Layout { channel: String, reason: String },
    /// An iceoryx2 call failed.
    #[error("channel {channel}: iceoryx2 {op} failed: {detail}")]
    Ipc {
        channel: String,
        op: &'static str,
        detail: String,
    },
}

impl MsgError {
    pub(crate) fn ipc(channel: &str, op: &'static str, detail: impl std::fmt::Debug) -> MsgError {
        MsgError::Ipc {
            channel: channel.to_string(),
            op,
            detail: format!("{detail:?}"),
        }
    }
}
