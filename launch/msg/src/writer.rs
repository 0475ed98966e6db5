//! Send-side tensor views: a stage writes each output straight into the payload.

use super::header::{Block64, MsgHeader, TensorEntry};
use super::layout::Layout;

/// Mutable views of the tensors of one [`Layout`] inside a payload.
///
/// The tensor regions start with unspecified contents (bytes of an earlier message): the
/// writer must fill every element. Padding between tensors is zeroed on creation.
pub struct TensorWriter<'a> {
    bytes: &'a mut [u8],
    entries: &'a [TensorEntry],
}

impl<'a> TensorWriter<'a> {
    /// `blocks` must hold at least `layout.blocks()` blocks.
    pub fn new(blocks: &'a mut [Block64], layout: &'a Layout) -> Self {
        let bytes = blocks_as_bytes_mut(blocks);
        let mut cursor = 0usize;
        for e in &layout.entries {
            bytes[cursor..e.offset as usize].fill(0);
            cursor = (e.offset + e.byte_len) as usize;
        }
        let end = layout.payload_bytes.min(bytes.len());
        bytes[cursor.min(end)..end].fill(0);
        TensorWriter {
            bytes,
            entries: &layout.entries,
        }
    }

    /// Views without touching the padding (already zeroed by [`TensorWriter::new`]).
    pub fn wrap(blocks: &'a mut [Block64], layout: &'a Layout) -> Self {
        TensorWriter {
            bytes: blocks_as_bytes_mut(blocks),
            entries: &layout.entries,
        }
    }

    fn region(&mut self, slot: usize) -> &mut [u8] {
        let e = &self.entries[slot];
        &mut self.bytes[e.offset as usize..(e.offset + e.byte_len) as usize]
    }

    /// Tensor `slot` of the layout as `&mut [f32]` (the caller chose the dtype in the layout).
    pub fn f32_mut(&mut self, slot: usize) -> &mut [f32] {
        bytemuck::cast_slice_mut(self.region(slot))
    }

    pub fn f64_mut(&mut self, slot: usize) -> &mut [f64] {
        bytemuck::cast_slice_mut(self.region(slot))
    }

    pub fn u32_mut(&mut self, slot: usize) -> &mut [u32] {
        bytemuck::cast_slice_mut(self.region(slot))
    }

    pub fn u8_mut(&mut self, slot: usize) -> &mut [u8] {
        self.region(slot)
    }

    /// Copies `src` (any plain-old-data slice of the tensor's byte length) into tensor `slot`.
    pub fn write<T: bytemuck::Pod>(&mut self, slot: usize, src: &[T]) {
        self.region(slot).copy_from_slice(bytemuck::cast_slice(src));
    }
}

/// Writes the layout's table into `header`.
pub fn write_table(header: &mut MsgHeader, layout: &Layout) {
    header.n_tensors = layout.entries.len() as u32;
    header.tensors[..layout.entries.len()].copy_from_slice(&layout.entries);
}

/// The blocks as bytes.
pub fn blocks_as_bytes(blocks: &[Block64]) -> &[u8] {
    // SAFETY: Block64 is `[u8; 64]` with alignment 64 and no padding.
    unsafe {
        std::slice::from_raw_parts(blocks.as_ptr().cast::<u8>(), std::mem::size_of_val(blocks))
    }
}

/// The blocks as mutable bytes.
pub fn blocks_as_bytes_mut(blocks: &mut [Block64]) -> &mut [u8] {
    // SAFETY: as above; the borrow of `blocks` is carried over.
    unsafe {
        std::slice::from_raw_parts_mut(
            blocks.as_mut_ptr().cast::<u8>(),
            std::mem::size_of_val(blocks),
        )
    }
}
