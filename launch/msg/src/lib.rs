//! Tensor messages over iceoryx2 shared memory.
//!
//! A message is a `#[repr(C)]` [`MsgHeader`] (ids, sender, timing trail, a table of up to
//! [`MAX_TENSORS`] tensors) plus a payload of 64-byte [`Block64`]s holding the tensors, each
//! 64-byte aligned. Senders lay tensors out with [`Layout`], loan a sample of exactly that
//! many blocks ([`TensorPublisher::loan`]) and write into it in place ([`TensorWriter`]).
//! Receivers validate everything once ([`MsgView::parse`]) and read `&[f32]`/`&[u32]` views in
//! place. Each pub-sub service is paired with an event service; consumers block in a
//! [`Inbox`] (an iceoryx2 `WaitSet` over the listeners), never spin.
//!
//! Copies: a stage whose crate API returns owned `Vec`s copies each output tensor once into
//! the loaned sample (`TensorWriter::write`, one memcpy), and a consumer whose crate API takes
//! owned `Vec`s copies once out of the view; nothing else is copied.

mod channel;
mod error;
mod frame;
mod header;
mod heartbeat;
mod inbox;
mod layout;
mod names;
mod view;
mod writer;

#[cfg(test)]
mod tests;

pub use channel::{
    pipeline_config, remove_pipeline_files, IpcNode, OutMsg, Qos, Received, TensorPublisher,
    TensorSubscriber,
};
pub use error::MsgError;
pub use frame::{encode_frame, split_frame, FRAME_MAGIC, HEADER_BYTES};
pub use header::{
    now_ns, Block64, MsgHeader, MsgKind, StageTime, TensorEntry, MAX_STAGE_TIMES, MAX_TENSORS,
    MSG_MAGIC, NO_ID, ROLE_PAIR, ROLE_SOURCE, ROLE_TARGET, TENSOR_ALIGN,
};
pub use heartbeat::{Heartbeat, HeartbeatMonitor, MAX_HEARTBEAT_SLOT};
pub use inbox::{Inbox, Wake};
pub use layout::{Layout, TensorSpec};
pub use names::{DType, StageId, TensorName, LINK_CHANNELS};
pub use view::{MsgView, TensorRef};
pub use writer::{blocks_as_bytes, blocks_as_bytes_mut, write_table, TensorWriter};
