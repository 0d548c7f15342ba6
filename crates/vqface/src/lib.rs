//! `vqface`: the layer between the research crates and the user-facing programs (the CLI, a
//! server). It owns the run — its configuration (`run.json`), presets and checkpoints — the
//! dataset (a corpus with its text and speech features as batches), training both stages,
//! the evaluation protocol of SPEC §6 (Tables 1 and 2, lip sync, code use, controllability,
//! Figure 3) and the generator a run makes.
//!
//! It takes paths and options and returns values; printing is the caller's (progress bars
//! and "wrote …" lines go to stderr).

pub mod assets;
pub mod baselines;
pub mod control;
pub mod dataset;
pub mod encoders;
pub mod error;
pub mod eval;
pub mod generate;
pub mod live;
pub mod plot;
pub mod run;
pub mod service;
pub mod train;

pub use error::{Context, Error, Result};
