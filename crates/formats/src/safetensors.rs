//! Float tensors in Hugging Face's safetensors format, through the `safetensors` crate: read
//! as f32 (from F32, F16 or BF16) and written as F32, for the weight converters (OpenCLIP →
//! Hugging Face names, CTranslate2 Whisper → Hugging Face names).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors, tensor::TensorView};

#[derive(Debug, thiserror::Error)]
pub enum SafetensorsError {
    #[error("{}: not a safetensors file: {reason}", path.display())]
    Read { path: PathBuf, reason: String },
    #[error("writing safetensors: {0}")]
    Write(String),
}

/// A tensor's shape and values.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

/// The float tensors of safetensors `bytes`, as f32; integer tensors (position ids and the
/// like) are left out. `path` names the file in errors.
pub fn read_floats(
    bytes: &[u8],
    path: &Path,
) -> Result<BTreeMap<String, Tensor>, SafetensorsError> {
    let bad = |reason: String| SafetensorsError::Read {
        path: path.to_path_buf(),
        reason,
    };
    let st = SafeTensors::deserialize(bytes).map_err(|e| bad(e.to_string()))?;
    let mut out = BTreeMap::new();
    for (name, view) in st.iter() {
        let raw = view.data();
        let data: Vec<f32> = match view.dtype() {
            Dtype::F32 => raw
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
            Dtype::F16 => raw
                .chunks_exact(2)
                .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
                .collect(),
            Dtype::BF16 => raw
                .chunks_exact(2)
                .map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32())
                .collect(),
            _ => continue,
        };
        let shape = view.shape().to_vec();
        out.insert(name.to_string(), Tensor { shape, data });
    }
    Ok(out)
}

/// `tensors` as safetensors bytes (F32, little-endian).
pub fn write_f32<'a>(
    tensors: impl IntoIterator<Item = (&'a str, &'a [usize], &'a [f32])>,
) -> Result<Vec<u8>, SafetensorsError> {
    let bytes: Vec<(&str, Vec<usize>, Vec<u8>)> = tensors
        .into_iter()
        .map(|(name, shape, data)| {
            let b = data.iter().flat_map(|v| v.to_le_bytes()).collect();
            (name, shape.to_vec(), b)
        })
        .collect();
    let views = bytes
        .iter()
        .map(|(name, shape, b)| {
            TensorView::new(Dtype::F32, shape.clone(), b)
                .map(|v| (*name, v))
                .map_err(|e| SafetensorsError::Write(format!("{name}: {e}")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    safetensors::serialize(views, None).map_err(|e| SafetensorsError::Write(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f32_round_trip_and_half_precision_reads() {
        let a = [1.5f32, -2.0, 0.25, 3.0, 0.0, -0.5];
        let bytes =
            write_f32([("a", &[2usize, 3][..], &a[..]), ("b", &[1][..], &[7.0][..])]).unwrap();
        let t = read_floats(&bytes, Path::new("x.safetensors")).unwrap();
        assert_eq!(t["a"].shape, vec![2, 3]);
        assert_eq!(t["a"].data, a.to_vec());
        assert_eq!(t["b"].data, vec![7.0]);
        // F16 / BF16 / I64 written by the crate itself: halves widen exactly, integers are left out.
        let h: Vec<u8> = [1.5f32, -2.0]
            .iter()
            .flat_map(|v| half::f16::from_f32(*v).to_le_bytes())
            .collect();
        let bf: Vec<u8> = [0.25f32, 3.0]
            .iter()
            .flat_map(|v| half::bf16::from_f32(*v).to_le_bytes())
            .collect();
        let ids: Vec<u8> = [4i64, 5].iter().flat_map(|v| v.to_le_bytes()).collect();
        let views = [
            ("h", TensorView::new(Dtype::F16, vec![2], &h).unwrap()),
            ("bf", TensorView::new(Dtype::BF16, vec![2], &bf).unwrap()),
            ("ids", TensorView::new(Dtype::I64, vec![2], &ids).unwrap()),
        ];
        let bytes = safetensors::serialize(views, None).unwrap();
        let t = read_floats(&bytes, Path::new("x.safetensors")).unwrap();
        assert_eq!(t["h"].data, vec![1.5, -2.0]);
        assert_eq!(t["bf"].data, vec![0.25, 3.0]);
        assert!(!t.contains_key("ids"));
    }

    #[test]
    fn garbage_is_an_error_naming_the_file() {
        for bytes in [
            &b""[..],
            b"\xff\xff\xff\xff\xff\xff\xff\x7f{}",
            b"\x02\0\0\0\0\0\0\0{x",
        ] {
            let e = read_floats(bytes, Path::new("model.safetensors"))
                .unwrap_err()
                .to_string();
            assert!(e.contains("model.safetensors"), "{e}");
        }
    }
}
