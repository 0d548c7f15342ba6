//! Loading text encoders from local Hugging Face folders. Nothing is downloaded.

use std::path::{Path, PathBuf};

use burn::store::{KeyRemapper, ModuleSnapshot};
use burn::tensor::Device;
use burn::tensor::{Bool, Int, Tensor, TensorData};

use crate::bert::{BertConfig, BertModel};
use crate::clip::{ClipTextConfig, ClipTextModel};
use crate::clip_tokenizer::{ClipTokenizer, TokenizerError};
use crate::wordpiece::WordPiece;

#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("{path}: {reason}")]
    File { path: PathBuf, reason: String },
    #[error(transparent)]
    Tokenizer(#[from] TokenizerError),
    /// The weights file (or folder) and what does not fit ([`formats::weights`]'s words).
    #[error("{path}: {reason}")]
    Weights { path: PathBuf, reason: String },
}

fn file(path: &Path, reason: impl std::fmt::Display) -> LoadError {
    LoadError::File {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

/// `dir/config.json`: its path (for errors) and its text.
fn config_json(dir: &Path) -> Result<(PathBuf, String), LoadError> {
    let path = dir.join("config.json");
    let text = std::fs::read_to_string(&path).map_err(|e| file(&path, e))?;
    Ok((path, text))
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
    let (cfg_path, text) = config_json(dir)?;
    let config = ClipTextConfig::from_json(&text).map_err(|e| file(&cfg_path, e))?;
    let mut model = config.init(device);
    // The text tower only: vision weights in a full CLIPModel checkpoint are left unused,
    // while a missing text weight is an error.
    load_weights(&mut model, dir, None)?;
    let tokenizer = folder_tokenizer(dir)?;
    Ok(Clip {
        config,
        model,
        tokenizer,
    })
}

/// Loads `model.safetensors` (or `pytorch_model.bin`) of `dir` into `model`, PyTorch layouts
/// adapted to burn's; tensors the model lacks are ignored, tensors the file lacks are an error.
fn load_weights<M: ModuleSnapshot>(
    model: &mut M,
    dir: &Path,
    remap: Option<KeyRemapper>,
) -> Result<(), LoadError> {
    formats::weights::load_hf_weights(model, dir, remap.unwrap_or_default())
        .map_err(|(path, reason)| LoadError::Weights { path, reason })?;
    Ok(())
}

/// CLIP's tokenizer from a model folder: `vocab.json` + `merges.txt`, `tokenizer.json`, or
/// OpenAI's `bpe_simple_vocab_16e6.txt.gz`.
pub fn folder_tokenizer(dir: &Path) -> Result<ClipTokenizer, LoadError> {
    let (v, m, tj, bpe) = (
        dir.join("vocab.json"),
        dir.join("merges.txt"),
        dir.join("tokenizer.json"),
        dir.join("bpe_simple_vocab_16e6.txt.gz"),
    );
    Ok(if v.is_file() && m.is_file() {
        ClipTokenizer::from_hf_files(&v, &m)?
    } else if tj.is_file() {
        ClipTokenizer::from_tokenizer_json(&tj)?
    } else if bpe.is_file() {
        ClipTokenizer::from_openai_bpe(&bpe)?
    } else {
        return Err(file(
            dir,
            "no tokenizer: expected vocab.json + merges.txt, tokenizer.json or bpe_simple_vocab_16e6.txt.gz",
        ));
    })
}

/// A loaded sentence-transformers BERT encoder (all-MiniLM-L6-v2) and its tokenizer.
pub struct MiniLm {
    pub config: BertConfig,
    pub model: BertModel,
    pub tokenizer: WordPiece,
    /// sentence-transformers' `max_seq_length` (256 for all-MiniLM-L6-v2).
    pub max_len: usize,
}

/// Loads a Hugging Face / sentence-transformers BERT folder: `config.json`,
/// `model.safetensors` or `pytorch_model.bin`, `tokenizer.json` (or `vocab.txt`).
pub fn load_minilm(dir: &Path, device: &Device) -> Result<MiniLm, LoadError> {
    let (cfg_path, text) = config_json(dir)?;
    let config: BertConfig = serde_json::from_str(&text)
        .map_err(|e| file(&cfg_path, format!("not a BERT config: {e}")))?;
    config.validate().map_err(|e| file(&cfg_path, e))?;
    let mut model = config.init(device);
    let remap = KeyRemapper::new()
        .add_pattern(r"^bert\.", "")
        .and_then(|r| r.add_pattern(r"\.attention\.self\.", ".attention.self_attn."))
        .expect("valid patterns");
    load_weights(&mut model, dir, Some(remap))?;
    let tj = dir.join("tokenizer.json");
    let tokenizer = if tj.is_file() {
        WordPiece::from_tokenizer_json(&tj)?
    } else {
        WordPiece::from_vocab_txt(&dir.join("vocab.txt"), true)?
    };
    let max_len = std::fs::read_to_string(dir.join("sentence_bert_config.json"))
        .ok()
        .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok())
        .and_then(|v| v["max_seq_length"].as_u64())
        .map_or(config.max_position_embeddings, |m| m as usize)
        .min(config.max_position_embeddings);
    Ok(MiniLm {
        config,
        model,
        tokenizer,
        max_len,
    })
}

impl MiniLm {
    /// Sentence embeddings `(N, d)`, L2-normalised.
    pub fn embed(&self, sentences: &[&str], device: &Device) -> Tensor<2> {
        let ids: Vec<Vec<u32>> = sentences
            .iter()
            .map(|s| self.tokenizer.encode(s, self.max_len))
            .collect();
        let t = ids.iter().map(Vec::len).max().unwrap_or(2);
        let n = ids.len();
        let mut flat = vec![self.tokenizer.pad as i64; n * t];
        let mut valid = vec![false; n * t];
        for (i, row) in ids.iter().enumerate() {
            for (j, &id) in row.iter().enumerate() {
                flat[i * t + j] = id as i64;
                valid[i * t + j] = true;
            }
        }
        let ids = Tensor::<2, Int>::from_data(TensorData::new(flat, [n, t]), device);
        let valid = Tensor::<2, Bool>::from_data(TensorData::new(valid, [n, t]), device);
        self.model.embed(ids, valid)
    }
}
