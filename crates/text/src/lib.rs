//! Text for vqface's emotion sentences: CLIP's byte-level BPE tokenizer ([`ClipTokenizer`]),
//! exact against OpenAI's implementation, and the CLIP text tower ([`clip::ClipTextModel`])
//! loaded from a local Hugging Face folder. The MiniLM encoder, the `learned` fallback and the
//! embedding cache are not built yet (issue 6).

pub mod clip;
pub mod clip_tokenizer;
pub mod loader;

pub use clip_tokenizer::{ClipTokenizer, TokenizerError};
pub use loader::{Clip, LoadError, load_clip};
