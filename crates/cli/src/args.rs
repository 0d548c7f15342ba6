//! Flag groups that several commands share, converted into the library's types.

use std::path::PathBuf;

/// `--run` and `--runs` of `generate`, `eval` and `serve`.
#[derive(clap::Args, Clone, Debug)]
pub struct RunArgs {
    /// The run (default: the newest under --runs).
    #[arg(long)]
    run: Option<PathBuf>,
    #[arg(long, default_value = vqface::run::DEFAULT_RUNS)]
    runs: PathBuf,
}

impl From<RunArgs> for vqface::run::RunChoice {
    fn from(a: RunArgs) -> Self {
        Self {
            run: a.run,
            runs: a.runs,
        }
    }
}

/// `--window` and `--overlap` of `generate` and `serve`: how offline generation cuts long
/// audio.
#[derive(clap::Args, Clone, Copy, Debug)]
pub struct WindowArgs {
    /// Window and overlap in frames for long audio (window: a multiple of 16, at least 32;
    /// overlap: at most half the window).
    #[arg(long, default_value_t = vqvae2::generator::DEFAULT_WINDOW)]
    window: usize,
    #[arg(long, default_value_t = vqvae2::generator::DEFAULT_OVERLAP)]
    overlap: usize,
}

impl From<WindowArgs> for vqface::service::Windowing {
    fn from(a: WindowArgs) -> Self {
        Self {
            window: a.window,
            overlap: a.overlap,
        }
    }
}

/// A flag group parsed from a command line, as the command would (tests).
#[cfg(test)]
pub fn parse<T: clap::Args + clap::FromArgMatches>(argv: &[&str]) -> T {
    let m = T::augment_args(clap::Command::new("test")).get_matches_from(argv);
    T::from_arg_matches(&m).expect("the flag group parses")
}
