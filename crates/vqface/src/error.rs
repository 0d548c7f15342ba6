//! The crate's error: a message with the chain of causes below it (the library errors of the
//! crates it calls keep their types as `source`).
//!
//! Written here rather than taken from `anyhow` because libraries in this workspace return
//! `thiserror` types; [`Context`] gives the same call-site ergonomics.

use std::fmt::Display;

type Source = Box<dyn std::error::Error + Send + Sync + 'static>;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// What failed (naming the file or the input), with its cause.
    #[error("{context}")]
    Context {
        context: String,
        #[source]
        source: Source,
    },
    /// A refused input or state, fully described by its message.
    #[error("{0}")]
    Message(String),
    #[error(transparent)]
    Other(Source),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub fn msg(m: impl Display) -> Self {
        Error::Message(m.to_string())
    }
}

macro_rules! from_errors {
    ($($t:ty),* $(,)?) => {
        $(impl From<$t> for Error {
            fn from(e: $t) -> Self {
                Error::Other(Box::new(e))
            }
        })*
    };
}

from_errors!(
    std::io::Error,
    serde_json::Error,
    toml::de::Error,
    corpus::CorpusError,
    flame::FlameError,
    flame::npy::NpyError,
    metrics::MetricsError,
    render::RenderError,
    speech::AudioError,
    speech::EncoderError,
    text::TextError,
    text::LoadError,
    text::TokenizerError,
    metrics::probe::ProbeError,
    vqvae2::GenerateError,
    retarget::RetargetError,
    vqvae2::train::TrainError,
);

/// `.context(…)` / `.with_context(|| …)` on results and options, as with `anyhow`.
pub trait Context<T> {
    fn context(self, c: impl Display) -> Result<T>;
    fn with_context<C: Display>(self, f: impl FnOnce() -> C) -> Result<T>;
}

impl<T, E: Into<Source>> Context<T> for std::result::Result<T, E> {
    fn context(self, c: impl Display) -> Result<T> {
        self.map_err(|e| Error::Context {
            context: c.to_string(),
            source: e.into(),
        })
    }

    fn with_context<C: Display>(self, f: impl FnOnce() -> C) -> Result<T> {
        self.map_err(|e| Error::Context {
            context: f().to_string(),
            source: e.into(),
        })
    }
}

impl<T> Context<T> for Option<T> {
    fn context(self, c: impl Display) -> Result<T> {
        self.ok_or_else(|| Error::msg(c))
    }

    fn with_context<C: Display>(self, f: impl FnOnce() -> C) -> Result<T> {
        self.ok_or_else(|| Error::msg(f()))
    }
}

/// `bail!(…)`: return a [`Error::Message`].
#[macro_export]
macro_rules! bail {
    ($($arg:tt)*) => {
        return Err($crate::Error::msg(format!($($arg)*)))
    };
}
