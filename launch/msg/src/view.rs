//! Receipt-side validation and in-place tensor views.
//!
//! [`MsgView::parse`] checks the whole header against the payload once (magic, kind, sender,
//! every table row: known name and dtype, 1..=4 dims, `shape x dtype size = byte_len`, 64-byte
//! aligned offset, in bounds, no overlap, no duplicate, finite floats where the name requires
//! it). After that the typed accessors hand out `&[f32]` / `&[u32]` ... views straight into
//! the shared-memory payload, with one more check of dtype and shape for the consumer.

use super::error::MsgError;
use super::header::{MsgHeader, MsgKind, MAX_STAGE_TIMES, MAX_TENSORS, MSG_MAGIC, TENSOR_ALIGN};
use super::names::{DType, StageId, TensorName};

/// One validated tensor, viewing the payload in place.
#[derive(Clone, Copy, Debug)]
pub struct TensorRef<'a> {
    pub name: TensorName,
    pub index: u16,
    pub dtype: DType,
    pub ndim: usize,
    pub shape: [usize; 4],
    pub bytes: &'a [u8],
}

impl TensorRef<'_> {
    pub fn dims(&self) -> &[usize] {
        &self.shape[..self.ndim]
    }
}

/// A validated message: header plus tensor views.
#[derive(Debug)]
pub struct MsgView<'a> {
    pub channel: &'a str,
    pub header: &'a MsgHeader,
    pub kind: MsgKind,
    pub sender: StageId,
    tensors: Vec<TensorRef<'a>>,
}

impl<'a> MsgView<'a> {
    /// Validates `header` against `payload` (which must start 64-byte aligned).
    pub fn parse(
        channel: &'a str,
        header: &'a MsgHeader,
        payload: &'a [u8],
    ) -> Result<Self, MsgError> {
        let bad = |reason: String| MsgError::BadHeader {
            channel: channel.to_string(),
            reason,
        };
        if header.magic != MSG_MAGIC {
            return Err(bad(format!(
                "magic {:#x}, expected {MSG_MAGIC:#x}",
                header.magic
            )));
        }
        let kind = MsgKind::from_id(header.kind)
            .ok_or_else(|| bad(format!("unknown kind {}", header.kind)))?;
        let sender = StageId::from_id(header.sender_stage)
            .ok_or_else(|| bad(format!("unknown sender stage {}", header.sender_stage)))?;
        let n = header.n_tensors as usize;
        if n > MAX_TENSORS {
            return Err(bad(format!("{n} tensors, at most {MAX_TENSORS}")));
        }
        if header.n_times as usize > MAX_STAGE_TIMES {
            return Err(bad(format!(
                "{} timing entries, at most {MAX_STAGE_TIMES}",
                header.n_times
            )));
        }
        if !(payload.as_ptr() as usize).is_multiple_of(TENSOR_ALIGN) {
            return Err(bad("payload is not 64-byte aligned".into()));
        }
        let mut tensors: Vec<TensorRef<'a>> = Vec::with_capacity(n);
        for (slot, e) in header.tensors[..n].iter().enumerate() {
            let fail = |tensor: String, reason: String| MsgError::BadTensor {
                channel: channel.to_string(),
                slot,
                tensor,
                reason,
            };
            let name = TensorName::from_id(e.name)
                .ok_or_else(|| fail(format!("id {}", e.name), "unknown tensor name id".into()))?;
            let label = format!("{name:?}[{}]", e.index);
            let dtype = DType::from_id(e.dtype)
                .ok_or_else(|| fail(label.clone(), format!("unknown dtype id {}", e.dtype)))?;
            let ndim = e.ndim as usize;
            if !(1..=4).contains(&ndim) {
                return Err(fail(label, format!("{ndim} dims, need 1..=4")));
            }
            let mut shape = [0usize; 4];
            let mut elems: u64 = 1;
            for (s, &dim) in shape.iter_mut().zip(&e.shape).take(ndim) {
                *s = dim as usize;
                elems = elems.saturating_mul(dim as u64);
            }
            let want = elems.saturating_mul(dtype.size() as u64);
            if want != e.byte_len {
                return Err(fail(
                    label,
                    format!(
                        "shape {:?} x {} bytes = {want}, table says {}",
                        &shape[..ndim],
                        dtype.size(),
                        e.byte_len
                    ),
                ));
            }
            if e.offset % TENSOR_ALIGN as u64 != 0 {
                return Err(fail(
                    label,
                    format!("offset {} not 64-byte aligned", e.offset),
                ));
            }
            let end = e
                .offset
                .checked_add(e.byte_len)
                .filter(|&end| end <= payload.len() as u64);
            let Some(end) = end else {
                return Err(fail(
                    label,
                    format!(
                        "bytes {}+{} beyond payload of {}",
                        e.offset,
                        e.byte_len,
                        payload.len()
                    ),
                ));
            };
            let bytes = &payload[e.offset as usize..end as usize];
            for other in &tensors {
                let (o0, o1) = (
                    other.bytes.as_ptr() as usize,
                    other.bytes.as_ptr() as usize + other.bytes.len(),
                );
                let (s0, s1) = (
                    bytes.as_ptr() as usize,
                    bytes.as_ptr() as usize + bytes.len(),
                );
                if other.name == name && other.index == e.index {
                    return Err(fail(label, "duplicate name and index".into()));
                }
                if s0 < o1 && o0 < s1 {
                    return Err(fail(
                        label,
                        format!("overlaps {:?}[{}]", other.name, other.index),
                    ));
                }
            }
            let t = TensorRef {
                name,
                index: e.index,
                dtype,
                ndim,
                shape,
                bytes,
            };
            if dtype.is_float() && name.requires_finite() {
                if let Some(i) = first_non_finite(&t) {
                    return Err(fail(label, format!("non-finite value at element {i}")));
                }
            }
            tensors.push(t);
        }
        Ok(MsgView {
            channel,
            header,
            kind,
            sender,
            tensors,
        })
    }

    pub fn tensors(&self) -> &[TensorRef<'a>] {
        &self.tensors
    }

    pub fn get(&self, name: TensorName, index: u16) -> Option<&TensorRef<'a>> {
        self.tensors
            .iter()
            .find(|t| t.name == name && t.index == index)
    }

    /// The tensor `name[index]` with `dtype` and a shape matching `expect` (`None` = any size).
    pub fn expect(
        &self,
        name: TensorName,
        index: u16,
        dtype: DType,
        expect: &[Option<usize>],
    ) -> Result<&TensorRef<'a>, MsgError> {
        let label = format!("{name:?}[{index}]");
        let t = self.get(name, index).ok_or_else(|| MsgError::Missing {
            channel: self.channel.to_string(),
            tensor: label.clone(),
        })?;
        let shape_ok = t.ndim == expect.len()
            && expect
                .iter()
                .zip(t.dims())
                .all(|(e, d)| e.is_none_or(|e| e == *d));
        if t.dtype != dtype || !shape_ok {
            let show = |e: &Option<usize>| e.map_or("_".to_string(), |v| v.to_string());
            return Err(MsgError::Unexpected {
                channel: self.channel.to_string(),
                tensor: label,
                expected: format!(
                    "{dtype:?} [{}]",
                    expect.iter().map(show).collect::<Vec<_>>().join(", ")
                ),
                got: format!("{:?} {:?}", t.dtype, t.dims()),
            });
        }
        Ok(t)
    }

    pub fn f32(
        &self,
        name: TensorName,
        index: u16,
        expect: &[Option<usize>],
    ) -> Result<(&'a [f32], [usize; 4]), MsgError> {
        let t = self.expect(name, index, DType::F32, expect)?;
        Ok((bytemuck::cast_slice(t.bytes), t.shape))
    }

    pub fn f64(
        &self,
        name: TensorName,
        index: u16,
        expect: &[Option<usize>],
    ) -> Result<(&'a [f64], [usize; 4]), MsgError> {
        let t = self.expect(name, index, DType::F64, expect)?;
        Ok((bytemuck::cast_slice(t.bytes), t.shape))
    }

    pub fn u32(
        &self,
        name: TensorName,
        index: u16,
        expect: &[Option<usize>],
    ) -> Result<(&'a [u32], [usize; 4]), MsgError> {
        let t = self.expect(name, index, DType::U32, expect)?;
        Ok((bytemuck::cast_slice(t.bytes), t.shape))
    }

    pub fn u8(&self, name: TensorName, index: u16) -> Result<&'a [u8], MsgError> {
        Ok(self.expect(name, index, DType::U8, &[None])?.bytes)
    }

    /// An `[n, 3]` f32 tensor as points, in place.
    pub fn points(&self, name: TensorName, index: u16) -> Result<&'a [[f32; 3]], MsgError> {
        let (flat, _) = self.f32(name, index, &[None, Some(3)])?;
        Ok(bytemuck::cast_slice(flat))
    }

    /// The text of an error record (lossy UTF-8), or "" when there is none.
    pub fn error_text(&self) -> String {
        self.u8(TensorName::ErrorText, 0)
            .map(|b| String::from_utf8_lossy(b).into_owned())
            .unwrap_or_default()
    }
}

fn first_non_finite(t: &TensorRef<'_>) -> Option<usize> {
    match t.dtype {
        DType::F32 => bytemuck::cast_slice::<u8, f32>(t.bytes)
            .iter()
            .position(|v| !v.is_finite()),
        DType::F64 => bytemuck::cast_slice::<u8, f64>(t.bytes)
            .iter()
            .position(|v| !v.is_finite()),
        _ => None,
    }
}
