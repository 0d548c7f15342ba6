//! Audio decoding and speech encoders.
//!
//! [`audio`] decodes any common format to mono 16 kHz; [`logmel`] is Whisper's log-mel front
//! end; [`encoder`] puts encoders behind [`SpeechEncoder`] with a per-clip [`FeatureCache`];
//! [`align`] maps encoder frames onto face frames.

pub mod align;
pub mod encoder;
pub mod logmel;
pub mod wav2vec2;
pub mod whisper;

/// Audio decoding lives in the [`audio`](::audio) crate (usable without the speech models).
pub use ::audio;
pub use ::audio::{
    Audio, AudioError, SPEECH_RATE, Samples, Spooled, load, load_16k, load_16k_spooled, resample,
};
pub use encoder::{EncoderError, FeatureCache, Features, LogMelEncoder, SpeechEncoder};
