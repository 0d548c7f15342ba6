//! The crate's error: a message with the chain of causes below it (the library errors of the
//! crates it calls keep their types as `source`).
//!
//! Written here rather than taken from `anyhow` because libraries in this workspace return
//! `thiserror` types; [`Context`] gives the same call-site ergonomics.

use std::fmt::Display;

type Source = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Shown as its own message (`{}`: the causes are its `source` chain, as `anyhow` prints
/// them), or with every cause on the same line (`{:#}`, as `anyhow`'s alternate form: what a
/// server answers or a log line holds).
#[derive(Debug)]
pub enum Error {
    /// What failed (naming the file or the input), with its cause.
    Context { context: String, source: Source },
    /// A refused input or state, fully described by its message.
    Message(String),
    /// A library error, shown as itself.
    Other(Source),
}

impl Display for Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if f.alternate() {
            return f.write_str(&report(self));
        }
        match self {
            Error::Context { context, .. } => f.write_str(context),
            Error::Message(m) => f.write_str(m),
            Error::Other(e) => Display::fmt(e, f),
        }
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Error::Context { source, .. } => Some(source.as_ref()),
            Error::Message(_) => None,
            Error::Other(e) => e.source(),
        }
    }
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

/// `e` and its causes on one line, `message: cause: …`, leaving out a cause whose text the
/// line already holds (many library errors name their cause in their own message too).
pub fn report(e: &(dyn std::error::Error + 'static)) -> String {
    let mut line = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !line.contains(&text) {
            line = format!("{line}: {text}");
        }
        cause = c.source();
    }
    line
}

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

#[cfg(test)]
mod tests {
    use super::{Context, report};

    /// A context over an error that names its own cause: the cause once, after the context.
    #[test]
    fn a_report_gives_each_cause_once() {
        let missing =
            std::fs::read("/nonexistent/x.npy").map_err(|source| flame::npy::NpyError::Io {
                path: "/nonexistent/x.npy".into(),
                source,
            });
        let e = missing.context("loading the template").unwrap_err();
        let line = report(&e);
        assert!(
            line.starts_with("loading the template: /nonexistent/x.npy: "),
            "{line}"
        );
        assert_eq!(
            line.matches("No such file or directory").count(),
            1,
            "{line}"
        );
        // The chain is kept for callers that walk it.
        assert!(std::error::Error::source(&e).is_some());
        assert_eq!(format!("{e:#}"), line);
        assert_eq!(e.to_string(), "loading the template");
    }
}
