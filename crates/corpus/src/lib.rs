//! Talking-face corpora in one on-disk format: 3DMEAD + MEAD ([`emote`]) and the synthetic
//! emotional talking corpus ([`synth`]), with TA-MEAD-style text ([`text`]), deterministic
//! splits ([`split`]) and frame-exact batching ([`batch`]).

pub mod batch;
pub mod clip;
pub mod degrade;
pub mod emote;
pub mod pauses;
pub mod split;
pub mod store;
pub mod synth;
pub mod text;

use std::path::{Path, PathBuf};

/// A progress bar over `len` clips labelled `what` (hidden when `quiet`).
pub(crate) fn clip_bar(what: &str, len: usize, quiet: bool) -> indicatif::ProgressBar {
    let bar = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(len as u64)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{what} {{bar:40}} {{pos}}/{{len}} clips {{eta}}"
        ))
        .expect("template"),
    );
    bar
}

pub use clip::{
    Clip, ClipMeta, Emotion, FPS, FRAME_DIM, Gender, SAMPLE_RATE, SAMPLES_PER_FRAME, SHAPE_DIM,
};
pub use split::{Identity, Split, SplitKind};
pub use store::Corpus;
pub use text::TextGenerator;

#[derive(Debug, thiserror::Error)]
pub enum CorpusError {
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{path}: {reason}")]
    Format { path: PathBuf, reason: String },
    /// An array file's own error (it names the file).
    #[error(transparent)]
    Npy(#[from] flame::npy::NpyError),
    #[error(transparent)]
    Audio(#[from] audio::AudioError),
    #[error("synthesis: {0}")]
    Synth(String),
}

impl CorpusError {
    pub(crate) fn io(path: &Path, error: std::io::Error) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            error,
        }
    }
}
