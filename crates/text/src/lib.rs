//! Text for vqface's emotion sentences. Today: CLIP's byte-level BPE tokenizer
//! ([`ClipTokenizer`]), exact against OpenAI's implementation. The CLIP and MiniLM text
//! encoders and the embedding cache are not built yet (issue 6).

pub mod clip_tokenizer;

pub use clip_tokenizer::{ClipTokenizer, TokenizerError};
