//! Shared by the baselines' test files.

#![allow(dead_code)]

/// burn's seed is per device and process-wide: tests that seed it or train (dropout) hold
/// this so parallel tests cannot reseed each other's streams mid-run.
static SEEDED: std::sync::Mutex<()> = std::sync::Mutex::new(());

pub fn seeded() -> std::sync::MutexGuard<'static, ()> {
    SEEDED.lock().unwrap_or_else(|e| e.into_inner())
}

use baselines::Clips;
use baselines::train::{Objective, fit_objective};
use burn::tensor::Device;
use vqvae2::trainer::{LrSchedule, RunDir, RunOptions, RunState, TrainConfig};

/// A test recipe: `epochs` at the constant rate `lr`, 2 clips a step, every step logged.
pub fn recipe(epochs: usize, lr: f64) -> TrainConfig {
    TrainConfig {
        epochs,
        batch_size: 2,
        lr_init: lr,
        lr_schedule: LrSchedule::Constant,
        log_every: 1,
        ..TrainConfig::default()
    }
}

pub fn quiet() -> RunOptions {
    RunOptions {
        quiet: true,
        ..RunOptions::default()
    }
}

/// `fit_objective` on the flex device, quietly, with `recipe`.
pub fn fit<O: Objective>(
    run: &RunDir,
    objective: O,
    model: O::Model,
    recipe: &TrainConfig,
    clips: &Clips,
    resume: bool,
) -> Result<RunState, vqvae2::trainer::TrainError> {
    let device = Device::flex();
    fit_objective(
        run,
        objective,
        model,
        recipe,
        clips,
        &device,
        resume,
        &quiet(),
    )
}
