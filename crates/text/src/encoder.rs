//! One interface over the text encoders, the `learned` fallback, and a sentence → embedding
//! cache (the same few hundred sentences recur every epoch).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use burn::module::Module;
use burn::nn::{Embedding, EmbeddingConfig};
use burn::tensor::{Device, Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::clip_tokenizer::TokenizerError;
use crate::loader::{Clip, MiniLm};

#[derive(Debug, thiserror::Error)]
pub enum TextError {
    #[error(transparent)]
    Tokenizer(#[from] TokenizerError),
    #[error("{path}: {reason}")]
    Cache { path: String, reason: String },
}

/// A frozen sentence encoder (shared across threads, as the speech encoders are: the server's
/// workers and the Python package's released GIL).
pub trait TextEncoder: Send + Sync {
    /// Identifies the encoder and its weights (cache entries are only valid for it).
    fn id(&self) -> String;
    /// Output width.
    fn dim(&self) -> usize;
    /// Sentences → `(N, dim)`.
    fn encode(&self, sentences: &[&str], device: &Device) -> Result<Tensor<2>, TextError>;
}

impl TextEncoder for Clip {
    fn id(&self) -> String {
        format!(
            "clip-text:{}x{}:{}",
            self.config.num_hidden_layers, self.config.hidden_size, self.config.projection_dim
        )
    }
    fn dim(&self) -> usize {
        self.config.projection_dim
    }
    fn encode(&self, sentences: &[&str], device: &Device) -> Result<Tensor<2>, TextError> {
        let mut ids = Vec::with_capacity(sentences.len() * 77);
        for s in sentences {
            ids.extend(self.tokenizer.tokenize(s)?.into_iter().map(i64::from));
        }
        let t = Tensor::<2, Int>::from_data(TensorData::new(ids, [sentences.len(), 77]), device);
        Ok(self.model.forward(t))
    }
}

impl TextEncoder for MiniLm {
    fn id(&self) -> String {
        format!(
            "minilm:{}x{}",
            self.config.num_hidden_layers, self.config.hidden_size
        )
    }
    fn dim(&self) -> usize {
        self.config.hidden_size
    }
    fn encode(&self, sentences: &[&str], device: &Device) -> Result<Tensor<2>, TextError> {
        Ok(self.embed(sentences, device))
    }
}

/// Words of a sentence for the `learned` encoder: lower-case letter runs.
pub fn words(sentence: &str) -> Vec<String> {
    sentence
        .split(|c: char| !c.is_alphabetic())
        .filter(|w| !w.is_empty())
        .map(str::to_lowercase)
        .collect()
}

/// Vocabulary of the `learned` encoder; index 0 is the unknown word.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnedVocab {
    pub words: Vec<String>,
}

impl LearnedVocab {
    /// Every word of `sentences`, sorted, after `<unk>`.
    pub fn build<'a>(sentences: impl IntoIterator<Item = &'a str>) -> Self {
        let mut set: Vec<String> = sentences.into_iter().flat_map(words).collect();
        set.sort();
        set.dedup();
        let mut words = vec!["<unk>".to_string()];
        words.extend(set);
        Self { words }
    }

    fn index(&self) -> HashMap<&str, usize> {
        self.words
            .iter()
            .enumerate()
            .map(|(i, w)| (w.as_str(), i))
            .collect()
    }

    /// Word ids `(N, L)` padded with −1 → returned as ids (padding mapped to 0) and a mask.
    pub fn ids(&self, sentences: &[&str]) -> (Vec<i64>, Vec<f32>, usize) {
        let index = self.index();
        let rows: Vec<Vec<i64>> = sentences
            .iter()
            .map(|s| {
                words(s)
                    .iter()
                    .map(|w| index.get(w.as_str()).copied().unwrap_or(0) as i64)
                    .collect()
            })
            .collect();
        let l = rows.iter().map(Vec::len).max().unwrap_or(1).max(1);
        let mut ids = vec![0i64; sentences.len() * l];
        let mut mask = vec![0.0f32; sentences.len() * l];
        for (i, r) in rows.iter().enumerate() {
            for (j, &w) in r.iter().enumerate() {
                ids[i * l + j] = w;
                mask[i * l + j] = 1.0;
            }
        }
        (ids, mask, l)
    }
}

/// The no-weights fallback: word embeddings averaged over the sentence, trained with the model.
#[derive(Module, Debug)]
pub struct LearnedText {
    pub embedding: Embedding,
}

impl LearnedText {
    pub fn new(vocab: &LearnedVocab, dim: usize, device: &Device) -> Self {
        Self {
            embedding: EmbeddingConfig::new(vocab.words.len(), dim).init(device),
        }
    }

    pub fn dim(&self) -> usize {
        self.embedding.weight.val().dims()[1]
    }

    /// Sentences → `(N, dim)`: the mean embedding of their words (`<unk>` for unknown ones).
    pub fn forward(&self, vocab: &LearnedVocab, sentences: &[&str], device: &Device) -> Tensor<2> {
        let (ids, mask, l) = vocab.ids(sentences);
        let n = sentences.len();
        let ids = Tensor::<2, Int>::from_data(TensorData::new(ids, [n, l]), device);
        let mask = Tensor::<3>::from_data(TensorData::new(mask, [n, l, 1]), device);
        let e = self.embedding.forward(ids) * mask.clone();
        let count = mask.sum_dim(1).clamp_min(1.0).reshape([n, 1]);
        e.sum_dim(1).reshape([n, self.dim()]) / count
    }
}

/// Sentence → embedding for one frozen encoder, persisted as JSON.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct EmbeddingCache {
    pub encoder: String,
    pub dim: usize,
    pub entries: BTreeMap<String, Vec<f32>>,
    #[serde(skip)]
    pub hits: usize,
    #[serde(skip)]
    pub misses: usize,
}

impl EmbeddingCache {
    pub fn new(encoder: &dyn TextEncoder) -> Self {
        Self {
            encoder: encoder.id(),
            dim: encoder.dim(),
            ..Self::default()
        }
    }

    /// Loads a cache file for `encoder`; a missing file gives an empty cache, a cache written
    /// for another encoder is an error.
    pub fn open(path: &Path, encoder: &dyn TextEncoder) -> Result<Self, TextError> {
        if !path.exists() {
            return Ok(Self::new(encoder));
        }
        let err = |reason: String| TextError::Cache {
            path: path.display().to_string(),
            reason,
        };
        let c: Self = serde_json::from_slice(&std::fs::read(path).map_err(|e| err(e.to_string()))?)
            .map_err(|e| err(format!("not an embedding cache: {e}")))?;
        if c.encoder != encoder.id() || c.dim != encoder.dim() {
            return Err(err(format!(
                "cache is for encoder {:?}, not {:?}",
                c.encoder,
                encoder.id()
            )));
        }
        Ok(c)
    }

    /// Embeddings of `sentences`, encoding only those not cached yet.
    pub fn get(
        &mut self,
        encoder: &dyn TextEncoder,
        sentences: &[&str],
        device: &Device,
    ) -> Result<Vec<Vec<f32>>, TextError> {
        let mut todo: Vec<&str> = sentences
            .iter()
            .copied()
            .filter(|s| !self.entries.contains_key(*s))
            .collect();
        todo.sort_unstable();
        todo.dedup();
        self.hits += sentences.len() - todo.len();
        self.misses += todo.len();
        // One sentence at a time: a sentence's embedding then never depends on what else was
        // encoded with it (padding in a batch moves the last bits), so the cache holds exactly
        // what encoding the sentence alone gives — what `generate` computes.
        for s in todo {
            let v = encoder
                .encode(&[s], device)?
                .into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .expect("f32");
            self.entries.insert(s.to_string(), v);
        }
        Ok(sentences.iter().map(|s| self.entries[*s].clone()).collect())
    }

    /// Writes the cache atomically.
    pub fn save(&self, path: &Path) -> Result<(), TextError> {
        let err = |e: std::io::Error| TextError::Cache {
            path: path.display().to_string(),
            reason: e.to_string(),
        };
        formats::write_atomic(path, &serde_json::to_vec(self).expect("json")).map_err(err)
    }
}
