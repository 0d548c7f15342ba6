//! Loading text encoders from local Hugging Face folders. Nothing is downloaded.

use std::path::{Path, PathBuf};

use burn::store::{ModuleSnapshot, PyTorchToBurnAdapter, PytorchStore, SafetensorsStore};
use burn::tensor::Device;

use crate::clip::{ClipTextConfig, ClipTextModel};
use crate::clip_tokenizer::{ClipTokenizer, TokenizerError};

#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("{path}: {reason}")]
    File { path: PathBuf, reason: String },
    #[error(transparent)]
    Tokenizer(#[from] TokenizerError),
    #[error("{path}: weights do not fit the model: {reason}")]
    Weights { path: PathBuf, reason: String },
}

fn file(path: &Path, reason: impl std::fmt::Display) -> LoadError {
    LoadError::File {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

/// A loaded CLIP text encoder and its tokenizer.
pub struct Clip {
    pub config: ClipTextConfig,
    pub model: ClipTextModel,
    pub tokenizer: ClipTokenizer,
}

/// Loads a Hugging Face CLIP folder (`openai/clip-vit-base-patch32` layout): `config.json`,
/// `model.safetensors` or `pytorch_model.bin`, and `vocab.json` + `merges.txt`.
pub fn load_clip(dir: &Path, device: &Device) -> Result<Clip, LoadError> {
    let cfg_path = dir.join("config.json");
    let text = std::fs::read_to_string(&cfg_path).map_err(|e| file(&cfg_path, e))?;
    let config = ClipTextConfig::from_json(&text).map_err(|e| file(&cfg_path, e))?;
    let mut model = config.init(device);
    let st = dir.join("model.safetensors");
    let pt = dir.join("pytorch_model.bin");
    // The text tower only: vision weights in a full CLIPModel checkpoint are left unused
    // (allow_partial), while a missing text weight is an error below.
    let result = if st.is_file() {
        let mut store = SafetensorsStore::from_file(&st)
            .with_from_adapter(PyTorchToBurnAdapter)
            .allow_partial(true);
        model.load_from(&mut store).map_err(|e| file(&st, e))?
    } else if pt.is_file() {
        let mut store = PytorchStore::from_file(&pt).allow_partial(true);
        model.load_from(&mut store).map_err(|e| file(&pt, e))?
    } else {
        return Err(file(dir, "no model.safetensors or pytorch_model.bin"));
    };
    let weights = if st.is_file() { st } else { pt };
    if !result.missing.is_empty() || !result.errors.is_empty() {
        let missing: Vec<String> = result.missing.iter().map(|(p, _)| p.clone()).collect();
        return Err(LoadError::Weights {
            path: weights,
            reason: format!(
                "missing {} (e.g. {}); errors: {:?}",
                missing.len(),
                missing
                    .iter()
                    .take(3)
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(", "),
                result.errors
            ),
        });
    }
    let tokenizer = ClipTokenizer::from_hf_files(&dir.join("vocab.json"), &dir.join("merges.txt"))?;
    Ok(Clip {
        config,
        model,
        tokenizer,
    })
}
