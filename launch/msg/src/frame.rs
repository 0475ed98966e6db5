//! Messages as bytes, for links that leave the host (the pipeline's Zenoh links).
//!
//! A frame is [`FRAME_MAGIC`], the header's bytes and the payload's bytes: the same message a
//! local subscriber reads from shared memory, in the sender's byte order. Splitting a frame
//! checks only the framing (magic, a whole header, a whole number of payload blocks); the
//! message itself is validated by its consumer with [`super::MsgView::parse`], exactly like a
//! local one, so a bad message from another host becomes the same error record as a bad
//! local one. A header from a host of the other byte order fails that validation on its
//! magic.

use super::error::MsgError;
use super::header::{Block64, MsgHeader};

/// First four bytes of every frame.
pub const FRAME_MAGIC: [u8; 4] = *b"D3FL";
/// Bytes of a header in a frame.
pub const HEADER_BYTES: usize = std::mem::size_of::<MsgHeader>();
/// Where the payload starts in a frame.
const PAYLOAD_AT: usize = FRAME_MAGIC.len() + HEADER_BYTES;

/// The frame of a message: magic, header, payload (`payload.len()` a multiple of 64).
pub fn encode_frame(header: &MsgHeader, payload: &[u8], out: &mut Vec<u8>) {
    out.clear();
    out.reserve(PAYLOAD_AT + payload.len());
    out.extend_from_slice(&FRAME_MAGIC);
    out.extend_from_slice(bytemuck::bytes_of(header));
    out.extend_from_slice(payload);
}

/// A frame's header and payload bytes. The header is copied out (a frame's bytes have no
/// alignment); the payload is a view.
pub fn split_frame<'a>(channel: &str, frame: &'a [u8]) -> Result<(MsgHeader, &'a [u8]), MsgError> {
    let bad = |reason: String| MsgError::BadHeader {
        channel: channel.to_string(),
        reason: format!("frame of {} bytes: {reason}", frame.len()),
    };
    if frame.len() < PAYLOAD_AT {
        return Err(bad(format!(
            "shorter than magic + header ({PAYLOAD_AT} bytes)"
        )));
    }
    if frame[..FRAME_MAGIC.len()] != FRAME_MAGIC {
        return Err(bad(format!(
            "frame magic {:?}, expected {:?}",
            &frame[..FRAME_MAGIC.len()],
            FRAME_MAGIC
        )));
    }
    let payload = &frame[PAYLOAD_AT..];
    if !payload.len().is_multiple_of(std::mem::size_of::<Block64>()) {
        return Err(bad(format!(
            "payload of {} bytes is not a whole number of 64-byte blocks",
            payload.len()
        )));
    }
    let header: MsgHeader = bytemuck::pod_read_unaligned(&frame[FRAME_MAGIC.len()..PAYLOAD_AT]);
    Ok((header, payload))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Layout, MsgView, TensorName, TensorSpec, TensorWriter};

    /// A message with one points tensor, as header + 64-byte aligned blocks.
    fn message() -> (MsgHeader, Vec<Block64>) {
        let layout = Layout::new("t", &[TensorSpec::f32(TensorName::Points, &[3, 3])]).unwrap();
        let mut blocks = vec![Block64::default(); layout.blocks()];
        let mut header = MsgHeader {
            pair_id: 7,
            sender_stage: crate::StageId::Fedl as u32,
            ..MsgHeader::default()
        };
        crate::write_table(&mut header, &layout);
        TensorWriter::new(&mut blocks, &layout).write(0, &[1.0f32, 2., 3., 4., 5., 6., 7., 8., 9.]);
        (header, blocks)
    }

    #[test]
    fn a_frame_round_trips_to_the_same_message() {
        let (header, blocks) = message();
        let mut frame = Vec::new();
        encode_frame(&header, crate::blocks_as_bytes(&blocks), &mut frame);
        let (h, payload) = split_frame("t", &frame).unwrap();
        assert_eq!(h, header);
        let mut copy = vec![Block64::default(); payload.len() / 64];
        crate::blocks_as_bytes_mut(&mut copy).copy_from_slice(payload);
        let view = MsgView::parse("t", &h, crate::blocks_as_bytes(&copy)).unwrap();
        assert_eq!(
            view.f32(TensorName::Points, 0, &[Some(3), Some(3)])
                .unwrap()
                .0[4],
            5.0
        );
    }

    #[test]
    fn broken_framing_is_a_typed_error_naming_the_channel() {
        let (header, blocks) = message();
        let mut frame = Vec::new();
        encode_frame(&header, crate::blocks_as_bytes(&blocks), &mut frame);
        let short = split_frame("fedl", &frame[..100]).unwrap_err().to_string();
        assert!(
            short.contains("fedl") && short.contains("shorter"),
            "{short}"
        );
        let ragged = split_frame("fedl", &frame[..frame.len() - 1])
            .unwrap_err()
            .to_string();
        assert!(ragged.contains("64-byte blocks"), "{ragged}");
        let mut wrong = frame.clone();
        wrong[0] = b'X';
        assert!(split_frame("fedl", &wrong)
            .unwrap_err()
            .to_string()
            .contains("magic"));
    }
}
