//! Audio decoding and speech encoders.
//!
//! `audio` decodes any common format to mono 16 kHz; `align` maps encoder frames onto face
//! frames.

pub mod align;
pub mod audio;

pub use audio::{Audio, AudioError, SPEECH_RATE, load, load_16k, resample};
