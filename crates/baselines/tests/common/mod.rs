//! Shared by the baselines' test files.

#![allow(dead_code)]

pub use testkit::{max_abs_diff, seeded};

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
        &RunOptions::quiet().resuming(resume),
    )
}
