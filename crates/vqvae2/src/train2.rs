//! Stage-2 training: the same recipe, run directory and exact resume as stage 1
//! ([`crate::train`]), with the frozen stage-1 model beside the trained one.
//!
//! The frozen model is [`Module::freeze`]d on the training device — no parameter requires a
//! gradient and dropout is off, so the alignment targets are deterministic (SPEC.md §4) — and
//! only [`Stage2`]'s gradients reach the optimiser.

use std::fs;
use std::io::Write;
use std::time::Instant;

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::Device;
use rand_chacha::ChaCha8Rng;

use crate::Stage1Config;
use crate::quantizer::usage;
use crate::stage1::Stage1;
use crate::stage2::{Stage2, Stage2Batch, Stage2Config};
use crate::train::{
    RunDir, RunOptions, RunState, TrainConfig, TrainError, adam, check_recipe, epoch_bar,
    epoch_order, io, load_model_bytes, noam, open_log, resume_from, same_config, save_epoch,
    scalar, start_run, step_rng,
};

/// Where stage-2 batches come from.
pub trait Stage2Data {
    fn train_len(&self) -> usize;
    fn train_batch(&self, items: &[usize], rng: &mut ChaCha8Rng, device: &Device) -> Stage2Batch;
    fn val_batches(&self, device: &Device) -> Vec<Stage2Batch>;
}

const CSV_HEADER: &str =
    "kind,epoch,step,lr,total,top,bottom,expression,jaw,top_perplexity,bottom_perplexity,val_total";

/// Mean validation loss (evaluation mode: arg-min codes, no dropout).
pub fn validate2(
    model: &Stage2,
    frozen: &Stage1,
    data: &dyn Stage2Data,
    device: &Device,
) -> Option<f64> {
    let batches = data.val_batches(device);
    if batches.is_empty() {
        return None;
    }
    let (mut total, mut weight) = (0.0, 0.0);
    for b in &batches {
        let n: usize = b.stage1.lengths.iter().sum();
        let targets = frozen.latents(&b.stage1);
        total += scalar(model.loss(frozen, targets, b).0.total) * n as f64;
        weight += n as f64;
    }
    Some(total / weight.max(1.0))
}

/// Trains (or resumes) stage 2 in `run` against the frozen `stage1` (plain-device weights).
#[allow(clippy::too_many_arguments)]
pub fn train_stage2(
    run: &RunDir,
    stage1_config: &Stage1Config,
    stage1: &Stage1,
    config: &Stage2Config,
    train_config: &TrainConfig,
    data: &dyn Stage2Data,
    device: &Device,
    resume: bool,
    opts: &RunOptions,
) -> Result<RunState, TrainError> {
    config.validate(stage1_config).map_err(TrainError::Config)?;
    check_recipe(train_config, data.train_len())?;
    fs::create_dir_all(&run.root).map_err(|e| io(&run.root, e))?;
    let ad = device.clone().autodiff();
    let frozen_ad = stage1.clone().fork(&ad).freeze();
    let frozen_valid = stage1.valid();
    ad.seed(train_config.seed);
    let mut model = config.init(stage1_config, &ad);
    let mut optim = adam(train_config);
    let mut state = RunState::default();
    if resume && run.state().exists() {
        (state, optim) = resume_from(run, &mut model, optim, |saved| {
            same_config(run, saved, "stage2", config, "stage-2")
        })?;
    } else {
        let cfg =
            serde_json::json!({"stage1": stage1_config, "stage2": config, "train": train_config});
        start_run(run, &cfg, CSV_HEADER)?;
    }
    let n = data.train_len();
    let steps_per_epoch = n.div_ceil(train_config.batch_size);
    let mut log = open_log(run)?;
    while state.epoch < train_config.epochs {
        let epoch = state.epoch;
        let order = epoch_order(train_config.seed, epoch, n);
        let bar = epoch_bar(
            "stage 2 epoch",
            epoch,
            train_config.epochs,
            steps_per_epoch,
            opts.quiet,
        );
        let started = Instant::now();
        let mut sums = [0.0f64; 5];
        let (mut top_codes, mut bottom_codes) = (Vec::new(), Vec::new());
        for chunk in order.chunks(train_config.batch_size) {
            if opts.stop_after_steps.is_some_and(|s| state.step >= s) {
                bar.abandon();
                return Ok(state);
            }
            let step = state.step + 1;
            let mut crop_rng = step_rng(train_config.seed, step, &ad);
            let batch = data.train_batch(chunk, &mut crop_rng, &ad);
            let targets = frozen_ad.latents(&batch.stage1);
            let (loss, out) = model.loss(&frozen_ad, targets, &batch);
            let lr = noam(
                step,
                stage1_config.d_model,
                train_config.lr_init,
                train_config.warmup,
            );
            let l = [
                scalar(loss.total.clone()),
                scalar(loss.top.clone()),
                scalar(loss.bottom.clone()),
                scalar(loss.expression.clone()),
                scalar(loss.jaw.clone()),
            ];
            if !l[0].is_finite() {
                return Err(TrainError::Diverged {
                    step,
                    loss: l[0] as f32,
                });
            }
            top_codes.extend(out.top_codes.unwrap_or_default());
            bottom_codes.extend(out.bottom_codes);
            let grads = GradientsParams::from_grads(loss.total.backward(), &model);
            model = optim.step(lr, model, grads);
            state.step = step;
            for (s, v) in sums.iter_mut().zip(l) {
                *s += v;
            }
            if step.is_multiple_of(train_config.log_every.max(1)) {
                writeln!(
                    log,
                    "step,{epoch},{step},{lr:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},,,",
                    l[0], l[1], l[2], l[3], l[4]
                )
                .map_err(|e| io(&run.log(), e))?;
            }
            let rate = bar.position() as f64 / started.elapsed().as_secs_f64().max(1e-9);
            bar.set_message(format!("loss {:.4e} · {rate:.2} steps/s", l[0]));
            bar.inc(1);
        }
        bar.finish_and_clear();
        let val = validate2(&model.valid(), &frozen_valid, data, device);
        state.epoch = epoch + 1;
        state.last_val = val;
        let steps = steps_per_epoch as f64;
        let tp = if top_codes.is_empty() {
            String::new()
        } else {
            format!(
                "{:.4}",
                usage(&top_codes, stage1_config.top_codes).perplexity
            )
        };
        let bp = usage(&bottom_codes, stage1_config.bottom_codes).perplexity;
        writeln!(
            log,
            "epoch,{epoch},{},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{tp},{bp:.4},{}",
            state.step,
            noam(
                state.step,
                stage1_config.d_model,
                train_config.lr_init,
                train_config.warmup
            ),
            sums[0] / steps,
            sums[1] / steps,
            sums[2] / steps,
            sums[3] / steps,
            sums[4] / steps,
            val.map(|v| format!("{v:.6e}")).unwrap_or_default()
        )
        .map_err(|e| io(&run.log(), e))?;
        log.flush().map_err(|e| io(&run.log(), e))?;
        save_epoch(run, &model, &optim, &mut state, val)?;
        if !opts.quiet {
            eprintln!(
                "stage 2 epoch {}/{}: train loss {:.4e}, val loss {}",
                state.epoch,
                train_config.epochs,
                sums[0] / steps,
                val.map(|v| format!("{v:.4e}"))
                    .unwrap_or_else(|| "n/a".into()),
            );
        }
    }
    Ok(state)
}

/// Loads a stage-2 checkpoint into a model built from the configs.
pub fn load_stage2(
    path: &std::path::Path,
    stage1_config: &Stage1Config,
    config: &Stage2Config,
    device: &Device,
) -> Result<Stage2, TrainError> {
    let bytes = fs::read(path).map_err(|e| io(path, e))?;
    let mut model = config.init(stage1_config, device);
    load_model_bytes(&mut model, bytes)
        .map_err(|e| io(path, format!("not a stage-2 checkpoint of this model: {e}")))?;
    Ok(model)
}
