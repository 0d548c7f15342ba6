//! Text for vqface's emotion sentences: CLIP's byte-level BPE tokenizer ([`ClipTokenizer`]),
//! exact against OpenAI's implementation, and the CLIP text tower ([`clip::ClipTextModel`])
//! and the MiniLM sentence encoder ([`bert::BertModel`], WordPiece tokenizer), each loaded from
//! a local Hugging Face folder; a `learned` fallback ([`LearnedText`]) for when no weights are
//! at hand; one [`TextEncoder`] interface; and an [`EmbeddingCache`]. Nothing is downloaded.

pub mod bert;
pub mod clip;
pub mod clip_tokenizer;
pub mod encoder;
pub mod loader;
pub mod openclip;
pub mod wordpiece;

pub use clip_tokenizer::{ClipTokenizer, TokenizerError};
pub use encoder::{EmbeddingCache, LearnedText, LearnedVocab, TextEncoder, TextError};
pub use loader::{Clip, LoadError, MiniLm, load_clip, load_minilm};
pub use openclip::load_open_clip;
pub use wordpiece::WordPiece;
