//! Writing a state dict in PyTorch's zip checkpoint format (what `torch.save` writes
//! since 1.6), readable by `torch.load` and by `candle_core::pickle`.
//!
//! Layout: `archive/data.pkl` (pickle protocol 2: optionally `{top_key: OrderedDict}`,
//! each tensor a `torch._utils._rebuild_tensor_v2(storage, 0, size, stride, False,
//! OrderedDict())` call whose storage is a persistent id `("storage", FloatStorage,
//! "<i>", "cpu", numel)`), `archive/data/<i>` (raw little-endian storage) and
//! `archive/version` (`3`).

use std::io::Write;
use std::path::Path;

use candle_core::{DType, Tensor};

use crate::error::{BackboneError, Result};

struct Pickle(Vec<u8>);

impl Pickle {
    fn op(&mut self, b: u8) {
        self.0.push(b);
    }
    fn unicode(&mut self, s: &str) {
        self.op(b'X');
        self.0.extend((s.len() as u32).to_le_bytes());
        self.0.extend(s.as_bytes());
    }
    fn global(&mut self, module: &str, name: &str) {
        self.op(b'c');
        self.0.extend(format!("{module}\n{name}\n").as_bytes());
    }
    fn int(&mut self, v: usize) -> Result<()> {
        let v = i32::try_from(v)
            .map_err(|_| BackboneError::Config(format!("{v} too large for the pickle writer")))?;
        self.op(b'J');
        self.0.extend(v.to_le_bytes());
        Ok(())
    }
    fn int_tuple(&mut self, vs: &[usize]) -> Result<()> {
        self.op(b'(');
        for &v in vs {
            self.int(v)?;
        }
        self.op(b't');
        Ok(())
    }
    fn ordered_dict(&mut self) {
        self.global("collections", "OrderedDict");
        self.op(b')');
        self.op(b'R');
    }
}

fn storage_class(dtype: DType) -> Result<&'static str> {
    Ok(match dtype {
        DType::F32 => "FloatStorage",
        DType::F64 => "DoubleStorage",
        DType::I64 => "LongStorage",
        DType::U8 => "ByteStorage",
        other => {
            return Err(BackboneError::Config(format!(
                "dtype {other:?} not supported by the checkpoint writer"
            )))
        }
    })
}

/// Writes `tensors` (in order) as a PyTorch zip checkpoint at `path`, under
/// `{top_key: state_dict}` when `top_key` is given (GeoTransformer uses `model`).
pub fn write_torch_zip(
    path: &Path,
    tensors: &[(String, Tensor)],
    top_key: Option<&str>,
) -> Result<()> {
    let io = |e: std::io::Error| BackboneError::File {
        path: path.to_path_buf(),
        msg: e.to_string(),
    };
    let zerr = |e: zip::result::ZipError| BackboneError::File {
        path: path.to_path_buf(),
        msg: e.to_string(),
    };
    let mut p = Pickle(vec![0x80, 2]);
    if let Some(key) = top_key {
        p.op(b'}');
        p.op(b'(');
        p.unicode(key);
    }
    p.ordered_dict();
    p.op(b'(');
    let mut storages = Vec::with_capacity(tensors.len());
    for (i, (name, t)) in tensors.iter().enumerate() {
        let t = t.contiguous()?;
        let dims = t.dims().to_vec();
        let mut stride = vec![1usize; dims.len()];
        for d in (0..dims.len().saturating_sub(1)).rev() {
            stride[d] = stride[d + 1] * dims[d + 1];
        }
        p.unicode(name);
        p.global("torch._utils", "_rebuild_tensor_v2");
        p.op(b'(');
        p.op(b'(');
        p.unicode("storage");
        p.global("torch", storage_class(t.dtype())?);
        p.unicode(&i.to_string());
        p.unicode("cpu");
        p.int(t.elem_count())?;
        p.op(b't');
        p.op(b'Q');
        p.int(0)?;
        p.int_tuple(&dims)?;
        p.int_tuple(&stride)?;
        p.op(0x89);
        p.ordered_dict();
        p.op(b't');
        p.op(b'R');
        storages.push(raw_bytes(&t)?);
    }
    p.op(b'u');
    if top_key.is_some() {
        p.op(b'u');
    }
    p.op(b'.');

    let file = std::fs::File::create(path).map_err(io)?;
    let mut zip = zip::ZipWriter::new(file);
    let opts =
        zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    zip.start_file("archive/data.pkl", opts).map_err(zerr)?;
    zip.write_all(&p.0).map_err(io)?;
    for (i, bytes) in storages.iter().enumerate() {
        zip.start_file(format!("archive/data/{i}"), opts)
            .map_err(zerr)?;
        zip.write_all(bytes).map_err(io)?;
    }
    zip.start_file("archive/version", opts).map_err(zerr)?;
    zip.write_all(b"3\n").map_err(io)?;
    zip.finish().map_err(zerr)?;
    Ok(())
}

fn raw_bytes(t: &Tensor) -> Result<Vec<u8>> {
    let flat = t.flatten_all()?;
    Ok(match t.dtype() {
        DType::F32 => flat
            .to_vec1::<f32>()?
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect(),
        DType::F64 => flat
            .to_vec1::<f64>()?
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect(),
        DType::I64 => flat
            .to_vec1::<i64>()?
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect(),
        DType::U8 => flat.to_vec1::<u8>()?,
        other => {
            return Err(BackboneError::Config(format!(
                "dtype {other:?} not supported by the checkpoint writer"
            )))
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checkpoint::{map_state_dict, read_torch_checkpoint};
    use candle_core::Device;
    use std::collections::HashMap;

    #[test]
    fn written_checkpoint_reads_back_through_candle_pickle_and_maps() {
        let dev = Device::Cpu;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ckpt.pth.tar");
        let a = Tensor::arange(0f32, 6.0, &dev)
            .unwrap()
            .reshape((2, 3))
            .unwrap();
        let b = Tensor::new(&[1.5f64, -2.25], &dev).unwrap();
        let c = Tensor::new(&[[[7f32]]], &dev).unwrap();
        let entries = vec![
            ("backbone.x.weight".to_string(), a.clone()),
            ("module.backbone.y.bias".to_string(), b.clone()),
            ("extra.z".to_string(), c),
        ];
        write_torch_zip(&path, &entries, Some("model")).unwrap();
        let back = read_torch_checkpoint(&path).unwrap();
        assert_eq!(back.len(), 3);
        let model = HashMap::from([
            (
                "backbone.x.weight".to_string(),
                Tensor::zeros((2, 3), DType::F32, &dev).unwrap(),
            ),
            (
                "backbone.y.bias".to_string(),
                Tensor::zeros(2, DType::F32, &dev).unwrap(),
            ),
            (
                "backbone.w.missing".to_string(),
                Tensor::ones(4, DType::F32, &dev).unwrap(),
            ),
        ]);
        let (out, report) = map_state_dict(back, &model).unwrap();
        assert_eq!(report.mapped, vec!["backbone.x.weight", "backbone.y.bias"]);
        assert_eq!(report.missing, vec!["backbone.w.missing"]);
        assert_eq!(report.unexpected, vec!["extra.z"]);
        assert!(report.mismatched.is_empty());
        assert_eq!(
            out["backbone.x.weight"].to_vec2::<f32>().unwrap(),
            a.to_vec2::<f32>().unwrap()
        );
        assert_eq!(
            out["backbone.y.bias"].to_vec1::<f32>().unwrap(),
            vec![1.5, -2.25]
        );
        assert_eq!(
            out["backbone.w.missing"].to_vec1::<f32>().unwrap(),
            vec![1.0; 4]
        );
        // Without a top-level key the state dict is the top-level object.
        write_torch_zip(&path, &entries[..1], None).unwrap();
        assert_eq!(read_torch_checkpoint(&path).unwrap().len(), 1);
        std::fs::write(&path, b"\x80\x02legacy").unwrap();
        assert!(read_torch_checkpoint(&path).is_err());
    }
}
