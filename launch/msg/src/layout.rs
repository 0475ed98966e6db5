//! Where each tensor goes in the payload: offsets aligned to [`TENSOR_ALIGN`], table rows.

use super::error::MsgError;
use super::header::{TensorEntry, MAX_TENSORS, TENSOR_ALIGN};
use super::names::{DType, TensorName};

/// A tensor a sender is about to write: name, element type, shape (1 to 4 dims).
#[derive(Clone, Debug, PartialEq)]
pub struct TensorSpec {
    pub name: TensorName,
    pub index: u16,
    pub dtype: DType,
    pub shape: Vec<usize>,
}

impl TensorSpec {
    pub fn new(name: TensorName, dtype: DType, shape: &[usize]) -> Self {
        TensorSpec {
            name,
            index: 0,
            dtype,
            shape: shape.to_vec(),
        }
    }

    pub fn f32(name: TensorName, shape: &[usize]) -> Self {
        Self::new(name, DType::F32, shape)
    }

    pub fn f64(name: TensorName, shape: &[usize]) -> Self {
        Self::new(name, DType::F64, shape)
    }

    pub fn u32(name: TensorName, shape: &[usize]) -> Self {
        Self::new(name, DType::U32, shape)
    }

    pub fn u8(name: TensorName, len: usize) -> Self {
        Self::new(name, DType::U8, &[len])
    }

    pub fn with_index(mut self, index: u16) -> Self {
        self.index = index;
        self
    }
}

/// The table rows and total payload size for a list of tensors.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    pub entries: Vec<TensorEntry>,
    /// Payload bytes, a multiple of 64 (at least 64).
    pub payload_bytes: usize,
}

impl Layout {
    /// Lays the tensors out in order, each starting on a 64-byte boundary.
    pub fn new(channel: &str, specs: &[TensorSpec]) -> Result<Layout, MsgError> {
        let err = |reason: String| MsgError::Layout {
            channel: channel.to_string(),
            reason,
        };
        if specs.len() > MAX_TENSORS {
            return Err(err(format!(
                "{} tensors, at most {MAX_TENSORS}",
                specs.len()
            )));
        }
        let mut entries = Vec::with_capacity(specs.len());
        let mut offset = 0usize;
        for spec in specs {
            if spec.shape.is_empty() || spec.shape.len() > 4 {
                return Err(err(format!(
                    "{:?}: {} dims, need 1..=4",
                    spec.name,
                    spec.shape.len()
                )));
            }
            let mut shape = [0u32; 4];
            let mut elems = 1usize;
            for (d, &n) in spec.shape.iter().enumerate() {
                shape[d] = u32::try_from(n)
                    .map_err(|_| err(format!("{:?}: dim {d} = {n} too large", spec.name)))?;
                elems = elems
                    .checked_mul(n)
                    .ok_or_else(|| err(format!("{:?}: size overflows", spec.name)))?;
            }
            let byte_len = elems * spec.dtype.size();
            entries.push(TensorEntry {
                name: spec.name as u16,
                index: spec.index,
                dtype: spec.dtype as u8,
                ndim: spec.shape.len() as u8,
                _pad: [0; 2],
                shape,
                offset: offset as u64,
                byte_len: byte_len as u64,
            });
            offset = align_up(offset + byte_len);
        }
        Ok(Layout {
            entries,
            payload_bytes: offset.max(TENSOR_ALIGN),
        })
    }

    /// Number of 64-byte blocks to loan.
    pub fn blocks(&self) -> usize {
        self.payload_bytes / TENSOR_ALIGN
    }
}

pub(crate) fn align_up(n: usize) -> usize {
    n.div_ceil(TENSOR_ALIGN) * TENSOR_ALIGN
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_are_64_aligned_and_sizes_are_exact() {
        let layout = Layout::new(
            "t",
            &[
                TensorSpec::f32(TensorName::Points, &[5, 3]), // 60 bytes
                TensorSpec::u32(TensorName::Patch, &[17]),    // 68 bytes
                TensorSpec::f64(TensorName::Transform, &[4, 4]), // 128 bytes
            ],
        )
        .unwrap();
        let offsets: Vec<u64> = layout.entries.iter().map(|e| e.offset).collect();
        assert_eq!(offsets, vec![0, 64, 192]);
        assert_eq!(layout.entries[1].byte_len, 68);
        assert_eq!(layout.payload_bytes, 320);
        assert_eq!(layout.blocks(), 5);
    }

    #[test]
    fn too_many_dims_or_tensors_is_an_error() {
        let five = TensorSpec::f32(TensorName::Points, &[1, 1, 1, 1, 1]);
        assert!(matches!(
            Layout::new("c", &[five]),
            Err(MsgError::Layout { .. })
        ));
        let many = vec![TensorSpec::u8(TensorName::Bytes, 1); MAX_TENSORS + 1];
        assert!(matches!(
            Layout::new("c", &many),
            Err(MsgError::Layout { .. })
        ));
        let empty = Layout::new("c", &[]).unwrap();
        assert_eq!(empty.blocks(), 1);
    }
}
