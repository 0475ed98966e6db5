//! The `#[repr(C)]` user header every tensor message carries, and the payload block type.
//!
//! The header holds the ids a consumer joins on, the timing trail of the stages the data went
//! through, and the table of tensors in the payload. The payload is a slice of [`Block64`]
//! (docs/method.md §15: `[u8]` with a 64-byte payload alignment would inflate every byte to 64).

use iceoryx2::prelude::ZeroCopySend;

/// Most tensors one message can carry.
pub const MAX_TENSORS: usize = 16;
/// Most stage timing entries one message can carry.
pub const MAX_STAGE_TIMES: usize = 16;
/// First word of every valid header ("D3F" + layout version 1).
pub const MSG_MAGIC: u32 = 0xD3F0_0001;
/// Alignment of every tensor inside the payload, bytes.
pub const TENSOR_ALIGN: usize = 64;

/// One 64-byte, 64-byte aligned payload block.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[repr(align(64))]
pub struct Block64(pub [u8; 64]);

impl Default for Block64 {
    fn default() -> Self {
        Block64([0; 64])
    }
}

/// What a message is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum MsgKind {
    /// Tensors for the ids in the header.
    Data = 1,
    /// The stage could not produce its output for these ids; the payload has an `ErrorText`.
    Error = 2,
    /// Control: re-send everything not yet finished (supervisor -> source).
    Resend = 3,
    /// Control: a pair is finished (sink -> source), `pair_id` names it.
    Done = 4,
}

impl MsgKind {
    pub fn from_id(id: u32) -> Option<MsgKind> {
        Some(match id {
            1 => MsgKind::Data,
            2 => MsgKind::Error,
            3 => MsgKind::Resend,
            4 => MsgKind::Done,
            _ => return None,
        })
    }
}

/// One row of the tensor table.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable,
)]
#[repr(C)]
pub struct TensorEntry {
    /// A [`crate::TensorName`] id.
    pub name: u16,
    /// Which one of several tensors with the same name (e.g. pyramid level).
    pub index: u16,
    /// A [`crate::DType`] id.
    pub dtype: u8,
    /// Number of used entries of `shape` (1..=4).
    pub ndim: u8,
    pub _pad: [u8; 2],
    pub shape: [u32; 4],
    /// Byte offset from the payload start; a multiple of [`TENSOR_ALIGN`].
    pub offset: u64,
    /// `product(shape) * dtype.size()`.
    pub byte_len: u64,
}

/// When one stage received its input and when it published its output.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable,
)]
#[repr(C)]
pub struct StageTime {
    /// A [`crate::StageId`] id.
    pub stage: u32,
    /// 0: per-pair work; 1: the target cloud; 2: the source cloud.
    pub role: u16,
    /// Replica index of the stage process.
    pub replica: u16,
    /// Wall clock (ns since the Unix epoch) when the last needed input was taken.
    pub t_in_ns: u64,
    /// Wall clock when the output was published.
    pub t_out_ns: u64,
}

/// Timing role of a [`StageTime`].
pub const ROLE_PAIR: u16 = 0;
pub const ROLE_TARGET: u16 = 1;
pub const ROLE_SOURCE: u16 = 2;

/// The user header of every tensor message.
// `Pod`: no padding anywhere (the derive checks it), so a header is sent across hosts as
// its bytes ([`super::frame`]).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct MsgHeader {
    pub magic: u32,
    /// A [`MsgKind`] id.
    pub kind: u32,
    /// Running number of the message at its first sender (for traces).
    pub frame_id: u64,
    /// The pair this message belongs to (`u64::MAX` for per-cloud messages).
    pub pair_id: u64,
    /// The cloud a per-cloud message belongs to (`u64::MAX` for per-pair messages).
    pub cloud_id: u64,
    pub target_cloud_id: u64,
    pub source_cloud_id: u64,
    /// A [`crate::StageId`] id.
    pub sender_stage: u32,
    /// How many pairs will use this cloud (per-cloud messages), else 0.
    pub uses: u32,
    pub n_tensors: u32,
    pub n_times: u32,
    pub times: [StageTime; MAX_STAGE_TIMES],
    pub tensors: [TensorEntry; MAX_TENSORS],
}

/// `u64::MAX`: "no id".
pub const NO_ID: u64 = u64::MAX;

impl Default for MsgHeader {
    fn default() -> Self {
        MsgHeader {
            magic: MSG_MAGIC,
            kind: MsgKind::Data as u32,
            frame_id: 0,
            pair_id: NO_ID,
            cloud_id: NO_ID,
            target_cloud_id: NO_ID,
            source_cloud_id: NO_ID,
            sender_stage: 0,
            uses: 0,
            n_tensors: 0,
            n_times: 0,
            times: [StageTime::default(); MAX_STAGE_TIMES],
            tensors: [TensorEntry::default(); MAX_TENSORS],
        }
    }
}

impl MsgHeader {
    /// The used timing entries (clamped to the table size).
    pub fn times(&self) -> &[StageTime] {
        &self.times[..(self.n_times as usize).min(MAX_STAGE_TIMES)]
    }

    /// Appends a timing entry; the oldest is dropped when the table is full.
    pub fn push_time(&mut self, t: StageTime) {
        let n = (self.n_times as usize).min(MAX_STAGE_TIMES);
        if n == MAX_STAGE_TIMES {
            self.times.copy_within(1.., 0);
            self.times[MAX_STAGE_TIMES - 1] = t;
        } else {
            self.times[n] = t;
            self.n_times = n as u32 + 1;
        }
    }

    /// Copies the ids and timing trail of `upstream` (not its tensors).
    pub fn inherit(&mut self, upstream: &MsgHeader) {
        self.frame_id = upstream.frame_id;
        self.pair_id = upstream.pair_id;
        self.cloud_id = upstream.cloud_id;
        self.target_cloud_id = upstream.target_cloud_id;
        self.source_cloud_id = upstream.source_cloud_id;
        self.uses = upstream.uses;
        for t in upstream.times() {
            self.push_time(*t);
        }
    }
}

/// Wall clock in ns since the Unix epoch (comparable across processes on one host).
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_is_64_aligned_and_timing_trail_keeps_the_newest() {
        assert_eq!(std::mem::align_of::<Block64>(), 64);
        assert_eq!(std::mem::size_of::<Block64>(), 64);
        let mut h = MsgHeader::default();
        for i in 0..(MAX_STAGE_TIMES as u64 + 3) {
            h.push_time(StageTime {
                t_in_ns: i,
                ..Default::default()
            });
        }
        assert_eq!(h.times().len(), MAX_STAGE_TIMES);
        assert_eq!(h.times()[0].t_in_ns, 3);
        assert_eq!(
            h.times()[MAX_STAGE_TIMES - 1].t_in_ns,
            MAX_STAGE_TIMES as u64 + 2
        );
        let mut down = MsgHeader::default();
        down.inherit(&h);
        assert_eq!(down.times(), h.times());
    }
}
