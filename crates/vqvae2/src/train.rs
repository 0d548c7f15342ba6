//! Stage-1 training: Adam with the Noam schedule, the masked loss, a run directory with a CSV
//! log, atomic checkpoints every epoch (`last` and `best` on validation loss), and exact resume.
//!
//! Determinism: the epoch's data order comes from `(seed, epoch)`, each step's crops and
//! dropout from `(seed, step)`, so a resumed run replays exactly what an uninterrupted one does.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::store::{BurnpackStore, ModuleSnapshot};
use burn::tensor::{Bytes, Device, Int, Tensor};
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::Stage1Config;
use crate::quantizer::{CodeUsage, usage};
use crate::stage1::{Batch, Stage1};

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("{path}: {reason}")]
    Io { path: PathBuf, reason: String },
    #[error("{path}: cannot resume: {reason}")]
    Resume { path: PathBuf, reason: String },
    #[error("configuration: {0}")]
    Config(String),
    #[error("training diverged at step {step}: loss is {loss}")]
    Diverged { step: u64, loss: f32 },
}

pub(crate) fn io(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

/// Optimisation settings (SPEC.md §3: Adam, Noam with init 1, warmup 5000, batch 64, 800 epochs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    pub epochs: usize,
    pub batch_size: usize,
    /// Noam `init` factor.
    pub lr_init: f64,
    pub warmup: u64,
    /// Clip the gradient norm to this, if set.
    pub grad_clip: Option<f64>,
    pub seed: u64,
    /// Write a step row to the CSV every this many steps.
    pub log_every: u64,
    /// Move codes unused in an epoch onto recent encoder outputs (and seed the codebooks from
    /// the first batch). Not in the reference, whose uniform(−1/K, 1/K) codebooks can collapse
    /// to a single code on small data; off by default so the paper recipe stays exact.
    pub code_reset: bool,
    /// Before the first step, set each codebook by k-means on the encoder's outputs over the
    /// training set (top first, then bottom through the new top codes). Not in the reference.
    pub kmeans_init: bool,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            epochs: 800,
            batch_size: 64,
            lr_init: 1.0,
            warmup: 5000,
            grad_clip: None,
            seed: 42,
            log_every: 10,
            code_reset: false,
            kmeans_init: false,
        }
    }
}

/// `lr = init · d^−0.5 · min(step^−0.5, step · warmup^−1.5)`, steps counted from 1.
pub fn noam(step: u64, d_model: usize, init: f64, warmup: u64) -> f64 {
    let s = step.max(1) as f64;
    init * (d_model as f64).powf(-0.5) * s.powf(-0.5).min(s * (warmup as f64).powf(-1.5))
}

/// Where the training data comes from. Implemented by the CLI over a corpus.
pub trait Stage1Data {
    fn train_len(&self) -> usize;
    /// A batch of the given training items; random crops are drawn from `rng`.
    fn train_batch(&self, items: &[usize], rng: &mut ChaCha8Rng, device: &Device) -> Batch;
    /// Validation batches (whole clips).
    fn val_batches(&self, device: &Device) -> Vec<Batch>;
    /// Per-dimension mean and standard deviation of the training frames (for
    /// [`Stage1Config::normalize`]); `None` if the data cannot say.
    fn face_stats(&self) -> Option<(Vec<f32>, Vec<f32>)> {
        None
    }
}

/// What a run directory's `state.json` records after each completed epoch.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct RunState {
    /// Completed epochs.
    pub epoch: usize,
    /// Optimiser steps taken.
    pub step: u64,
    pub best_val: Option<f64>,
    pub best_epoch: Option<usize>,
    pub last_val: Option<f64>,
}

/// Options that are not part of the model's recipe.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Stop (as if killed) after this many steps in total, without a checkpoint. For tests of
    /// resume after an interruption.
    pub stop_after_steps: Option<u64>,
    pub quiet: bool,
}

/// File layout of a run directory.
pub struct RunDir {
    pub root: PathBuf,
}

impl RunDir {
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }
    pub fn config(&self) -> PathBuf {
        self.root.join("config.json")
    }
    pub fn log(&self) -> PathBuf {
        self.root.join("log.csv")
    }
    pub fn state(&self) -> PathBuf {
        self.root.join("state.json")
    }
    pub fn last_model(&self) -> PathBuf {
        self.root.join("last.bpk")
    }
    pub fn last_optim(&self) -> PathBuf {
        self.root.join("last.optim")
    }
    pub fn best_model(&self) -> PathBuf {
        self.root.join("best.bpk")
    }
}

/// An exclusive lock on a run directory, held while a process trains into it: `DIR/lock`
/// holds the owner's pid and is removed on drop. A lock whose process is gone (no
/// `/proc/PID`) is stale and taken over.
#[derive(Debug)]
pub struct RunLock {
    path: PathBuf,
}

impl RunLock {
    pub fn acquire(dir: &Path) -> Result<Self, TrainError> {
        let path = dir.join("lock");
        for _ in 0..2 {
            match fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)
            {
                Ok(mut f) => {
                    writeln!(f, "{}", std::process::id()).map_err(|e| io(&path, e))?;
                    return Ok(Self { path });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let holder = fs::read_to_string(&path).unwrap_or_default();
                    let pid: Option<u32> = holder.trim().parse().ok();
                    let alive = match pid {
                        Some(p) => {
                            Path::new(&format!("/proc/{p}")).exists() || !cfg!(target_os = "linux")
                        }
                        None => false,
                    };
                    if alive {
                        return Err(TrainError::Config(format!(
                            "{} is in use by another training process (pid {}); wait for it to \
                             finish, or remove {} if that process is gone",
                            dir.display(),
                            holder.trim(),
                            path.display()
                        )));
                    }
                    // Stale: its process is gone (or it never wrote a pid).
                    fs::remove_file(&path).map_err(|e| io(&path, e))?;
                }
                Err(e) => return Err(io(&path, e)),
            }
        }
        Err(io(&path, "could not take the lock"))
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        let _ = fs::remove_file(&self.path);
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), TrainError> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    {
        let mut f = fs::File::create(&tmp).map_err(|e| io(&tmp, e))?;
        f.write_all(bytes).map_err(|e| io(&tmp, e))?;
        f.sync_all().map_err(|e| io(&tmp, e))?;
    }
    fs::rename(&tmp, path).map_err(|e| io(path, e))
}

/// Serialises a model's weights (burnpack, parameter ids kept so optimiser state matches).
pub fn model_bytes<M: Module>(model: &M) -> Result<Vec<u8>, String> {
    let mut store = BurnpackStore::from_bytes(None);
    model.save_into(&mut store).map_err(|e| e.to_string())?;
    store
        .get_bytes()
        .map(|b| b.to_vec())
        .map_err(|e| e.to_string())
}

/// Loads weights saved by [`model_bytes`] into `model` (built from the same config).
pub fn load_model_bytes<M: Module>(model: &mut M, bytes: Vec<u8>) -> Result<(), String> {
    let mut store = BurnpackStore::from_bytes(Some(Bytes::from_bytes_vec(bytes)));
    model
        .load_from(&mut store)
        .map(|_| ())
        .map_err(|e| e.to_string())
}

/// Loads a checkpoint file into a model built from `config` on `device`.
pub fn load_checkpoint(
    path: &Path,
    config: &Stage1Config,
    device: &Device,
) -> Result<Stage1, TrainError> {
    let bytes = fs::read(path).map_err(|e| io(path, e))?;
    let mut model = config.init(device);
    load_model_bytes(&mut model, bytes)
        .map_err(|e| io(path, format!("not a checkpoint of this model: {e}")))?;
    Ok(model)
}

const CSV_HEADER: &str = "kind,epoch,step,lr,total,top,bottom,expression,jaw,top_perplexity,top_dead,bottom_perplexity,bottom_dead,val_total,val_expression,val_jaw,val_top_perplexity,val_top_dead,val_bottom_perplexity,val_bottom_dead,restarted";

/// Scalars of one step.
#[derive(Debug, Clone, Copy, Default)]
struct StepLoss {
    total: f64,
    top: f64,
    bottom: f64,
    expression: f64,
    jaw: f64,
}

pub(crate) fn scalar(t: Tensor<1>) -> f64 {
    t.into_scalar::<f32>() as f64
}

fn valid_codes(codes: Tensor<2, Int>, lengths: &[usize], t_level: usize) -> Vec<usize> {
    let [_, t] = codes.dims();
    let v: Vec<i64> = codes
        .into_data()
        .convert::<i64>()
        .try_into_vec::<i64>()
        .unwrap_or_default();
    let mut out = Vec::new();
    for (b, &l) in lengths.iter().enumerate() {
        let n = l.div_ceil(t_level).min(t);
        out.extend(v[b * t..b * t + n].iter().map(|&x| x as usize));
    }
    out
}

/// Host rows `(N, d)` of the valid frames of latents `(B, T/level, d)`.
fn valid_rows(z: Tensor<3>, lengths: &[usize], level: usize) -> Vec<f32> {
    let [_, t, d] = z.dims();
    let v = z
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap_or_default();
    let mut out = Vec::new();
    for (b, &l) in lengths.iter().enumerate() {
        let n = l.div_ceil(level).min(t);
        out.extend_from_slice(&v[b * t * d..(b * t + n) * d]);
    }
    out
}

const POOL_ROWS: usize = 4096;

/// Adds latent rows to a bounded candidate pool.
fn pool(pool: &mut Vec<f32>, rows: Vec<f32>, d: usize, rng: &mut ChaCha8Rng) {
    use rand::Rng;
    for row in rows.chunks_exact(d) {
        let n = pool.len() / d;
        if n < POOL_ROWS {
            pool.extend_from_slice(row);
        } else {
            let i = rng.gen_range(0..n);
            pool[i * d..(i + 1) * d].copy_from_slice(row);
        }
    }
}

/// Dead-code reset of both codebooks; with empty code lists every code counts as unused.
fn reset_codes(
    model: &mut Stage1,
    top_codes: &[usize],
    bottom_codes: &[usize],
    recent_top: &[f32],
    recent_bottom: &[f32],
    c: &Stage1Config,
    rng: &mut ChaCha8Rng,
) -> usize {
    let counts = |codes: &[usize], k: usize| {
        let mut h = vec![0usize; k];
        for &i in codes {
            if i < k {
                h[i] += 1;
            }
        }
        h
    };
    let mut moved = 0;
    if let Some(q) = model.quantizer_top.as_mut() {
        moved += q.reset_dead(&counts(top_codes, c.top_codes), recent_top, rng);
    }
    moved += model.quantizer_bottom.reset_dead(
        &counts(bottom_codes, c.bottom_codes),
        recent_bottom,
        rng,
    );
    moved
}

/// Stage 1 on the validation clips (evaluation mode, arg-min codes): losses averaged over
/// frames, and how each codebook is used.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Validation {
    pub total: f64,
    pub expression: f64,
    pub jaw: f64,
    pub top: Option<CodeUsage>,
    pub bottom: CodeUsage,
}

/// Validation of `model` (no dropout); `None` without validation clips.
pub fn validate(model: &Stage1, data: &dyn Stage1Data, device: &Device) -> Option<Validation> {
    let batches = data.val_batches(device);
    if batches.is_empty() {
        return None;
    }
    let (mut total, mut expression, mut jaw, mut weight) = (0.0, 0.0, 0.0, 0.0);
    let (mut top_codes, mut bottom_codes) = (Vec::new(), Vec::new());
    for b in &batches {
        let n: usize = b.lengths.iter().sum();
        let out = model.forward(b);
        total += scalar(out.loss.total) * n as f64;
        expression += scalar(out.loss.expression) * n as f64;
        jaw += scalar(out.loss.jaw) * n as f64;
        weight += n as f64;
        if let Some(c) = out.top_codes {
            top_codes.extend(valid_codes(c, &b.lengths, 16));
        }
        bottom_codes.extend(valid_codes(out.bottom_codes, &b.lengths, 8));
    }
    let w = weight.max(1.0);
    Some(Validation {
        total: total / w,
        expression: expression / w,
        jaw: jaw / w,
        top: model
            .quantizer_top
            .as_ref()
            .map(|q| usage(&top_codes, q.codes())),
        bottom: usage(&bottom_codes, model.quantizer_bottom.codes()),
    })
}

/// k-means initialisation of both codebooks on the encoder's outputs over the training set
/// (evaluation mode): the top codebook first, then the bottom one on latents computed
/// through the new top codes. Returns the rows used per level.
fn kmeans_codebooks(
    model: &mut Stage1,
    data: &dyn Stage1Data,
    seed: u64,
    batch_size: usize,
    device: &Device,
) -> (usize, usize) {
    let n = data.train_len();
    let order: Vec<usize> = (0..n).collect();
    let collect = |m: &Stage1, top: bool| -> (Vec<f32>, usize) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6b6d);
        let mut rows = Vec::new();
        for chunk in order.chunks(batch_size.max(1)) {
            let batch = data.train_batch(chunk, &mut rng, device);
            let (z_top, z_bottom) = m.latents(&batch);
            match (top, z_top, &m.quantizer_top) {
                (true, Some(z), Some(q)) => {
                    rows.extend(valid_rows(q.project(z), &batch.lengths, 16))
                }
                (false, _, _) => rows.extend(valid_rows(
                    m.quantizer_bottom.project(z_bottom),
                    &batch.lengths,
                    8,
                )),
                _ => {}
            }
        }
        let d = m.quantizer_bottom.codebook.val().dims()[1];
        let count = rows.len() / d.max(1);
        (rows, count)
    };
    let steps = n.div_ceil(batch_size.max(1)).max(1) as f64;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6b6d_6561);
    let mut used = (0, 0);
    if model.quantizer_top.is_some() {
        let (rows, count) = collect(&model.valid(), true);
        if let Some(q) = model.quantizer_top.as_mut() {
            q.kmeans_init(&rows, count as f64 / steps, 20, &mut rng);
        }
        used.0 = count;
    }
    let (rows, count) = collect(&model.valid(), false);
    model
        .quantizer_bottom
        .kmeans_init(&rows, count as f64 / steps, 20, &mut rng);
    used.1 = count;
    used
}

/// Trains (or resumes) stage 1 in `run`. `device` is the plain device; training runs on its
/// autodiff decorator. Returns the final state.
pub fn train(
    run: &RunDir,
    model_config: &Stage1Config,
    train_config: &TrainConfig,
    data: &dyn Stage1Data,
    device: &Device,
    resume: bool,
    opts: &RunOptions,
) -> Result<RunState, TrainError> {
    model_config.validate().map_err(TrainError::Config)?;
    check_recipe(train_config, data.train_len())?;
    fs::create_dir_all(&run.root).map_err(|e| io(&run.root, e))?;
    let ad = device.clone().autodiff();
    // Seeded initialisation: the same config and seed give the same starting weights.
    ad.seed(train_config.seed);
    let mut model = model_config.init(&ad);
    let mut optim = adam(train_config);
    let mut state = RunState::default();

    if resume && run.state().exists() {
        (state, optim) = resume_from(run, &mut model, optim, |saved| {
            same_config(run, saved, "model", model_config, "model")
        })?;
    } else {
        let cfg = serde_json::json!({"model": model_config, "train": train_config});
        start_run(run, &cfg, CSV_HEADER)?;
    }

    let n = data.train_len();
    let steps_per_epoch = n.div_ceil(train_config.batch_size);
    let mut log = open_log(run)?;
    let has_top = model.has_top();
    if model_config.normalize && state.step == 0 {
        let (mean, std) = data.face_stats().ok_or_else(|| {
            TrainError::Config("normalize needs training-set face statistics".into())
        })?;
        if mean.len() != model_config.face_dim || std.len() != model_config.face_dim {
            return Err(TrainError::Config(format!(
                "face statistics have {} values, the model {}",
                mean.len(),
                model_config.face_dim
            )));
        }
        model.set_face_stats(&mean, &std);
    }
    if train_config.kmeans_init && state.step == 0 {
        let (top, bottom) = kmeans_codebooks(
            &mut model,
            data,
            train_config.seed,
            train_config.batch_size,
            device,
        );
        if !opts.quiet {
            eprintln!("codebooks: k-means on {top} top and {bottom} bottom encoder outputs");
        }
    }

    while state.epoch < train_config.epochs {
        let epoch = state.epoch;
        let order = epoch_order(train_config.seed, epoch, n);
        let bar = epoch_bar(
            "epoch",
            epoch,
            train_config.epochs,
            steps_per_epoch,
            opts.quiet,
        );
        let started = Instant::now();
        let mut sum = StepLoss::default();
        let (mut top_codes, mut bottom_codes) = (Vec::new(), Vec::new());
        let (mut recent_top, mut recent_bottom) = (Vec::new(), Vec::new());
        let mut restarted = 0usize;
        for chunk in order.chunks(train_config.batch_size) {
            if opts.stop_after_steps.is_some_and(|s| state.step >= s) {
                bar.abandon();
                return Ok(state);
            }
            let step = state.step + 1;
            let mut crop_rng = step_rng(train_config.seed, step, &ad);
            let batch = data.train_batch(chunk, &mut crop_rng, &ad);
            let out = model.forward(&batch);
            let lr = noam(
                step,
                model_config.d_model,
                train_config.lr_init,
                train_config.warmup,
            );
            let l = StepLoss {
                total: scalar(out.loss.total.clone()),
                top: scalar(out.loss.top.clone()),
                bottom: scalar(out.loss.bottom.clone()),
                expression: scalar(out.loss.expression.clone()),
                jaw: scalar(out.loss.jaw.clone()),
            };
            if !l.total.is_finite() {
                return Err(TrainError::Diverged {
                    step,
                    loss: l.total as f32,
                });
            }
            let step_top = out
                .top_codes
                .clone()
                .map(|c| valid_codes(c, &batch.lengths, 16))
                .unwrap_or_default();
            let step_bottom = valid_codes(out.bottom_codes.clone(), &batch.lengths, 8);
            top_codes.extend_from_slice(&step_top);
            bottom_codes.extend_from_slice(&step_bottom);
            // EMA statistics come from this step's latents and codes (before the update).
            let ema_rows = model_config.ema_decay.map(|_| {
                (
                    out.z_top_code
                        .clone()
                        .map(|z| valid_rows(z.detach(), &batch.lengths, 16))
                        .unwrap_or_default(),
                    valid_rows(out.z_bottom_code.clone().detach(), &batch.lengths, 8),
                )
            });
            if train_config.code_reset {
                // Candidates for dead codes: this epoch's latents (the latest batch replaces
                // a random half when the pool is full).
                let d = model.quantizer_bottom.codebook.val().dims()[1];
                pool(
                    &mut recent_bottom,
                    valid_rows(out.z_bottom_code.clone(), &batch.lengths, 8),
                    d,
                    &mut crop_rng,
                );
                if let Some(z) = out.z_top_code.clone() {
                    pool(
                        &mut recent_top,
                        valid_rows(z, &batch.lengths, 16),
                        d,
                        &mut crop_rng,
                    );
                }
            }
            let grads = GradientsParams::from_grads(out.loss.total.backward(), &model);
            model = optim.step(lr, model, grads);
            state.step = step;
            if let (Some(decay), Some((rows_top, rows_bottom))) = (model_config.ema_decay, ema_rows)
            {
                let share = model_config.restart_share;
                if let Some(q) = model.quantizer_top.as_mut() {
                    restarted += q
                        .ema_update(&rows_top, &step_top, decay, share, &mut crop_rng)
                        .restarted;
                }
                restarted += model
                    .quantizer_bottom
                    .ema_update(&rows_bottom, &step_bottom, decay, share, &mut crop_rng)
                    .restarted;
            }
            if train_config.code_reset && step == 1 && !train_config.kmeans_init {
                // Data-dependent start: every code on an encoder output of the first batch.
                let mut rng = ChaCha8Rng::seed_from_u64(train_config.seed ^ 0xc0de);
                reset_codes(
                    &mut model,
                    &[],
                    &[],
                    &recent_top,
                    &recent_bottom,
                    model_config,
                    &mut rng,
                );
            }
            sum.total += l.total;
            sum.top += l.top;
            sum.bottom += l.bottom;
            sum.expression += l.expression;
            sum.jaw += l.jaw;
            if step.is_multiple_of(train_config.log_every.max(1)) {
                writeln!(
                    log,
                    "step,{epoch},{step},{lr:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},,,,,,,,,,,,",
                    l.total, l.top, l.bottom, l.expression, l.jaw
                )
                .map_err(|e| io(&run.log(), e))?;
            }
            let rate = bar.position() as f64 / started.elapsed().as_secs_f64().max(1e-9);
            bar.set_message(format!("loss {:.4e} · {rate:.2} steps/s", l.total));
            bar.inc(1);
        }
        bar.finish_and_clear();
        if train_config.code_reset {
            let mut rng = ChaCha8Rng::seed_from_u64(train_config.seed ^ 0xc0de);
            rng.set_stream(epoch as u64 + 1);
            let moved = reset_codes(
                &mut model,
                &top_codes,
                &bottom_codes,
                &recent_top,
                &recent_bottom,
                model_config,
                &mut rng,
            );
            restarted += moved;
        }

        let steps = steps_per_epoch as f64;
        let vstats = validate(&model.valid(), data, device);
        let val = vstats.map(|v| v.total);
        state.epoch = epoch + 1;
        state.last_val = val;
        let tu = has_top.then(|| usage(&top_codes, model_config.top_codes));
        let bu = usage(&bottom_codes, model_config.bottom_codes);
        let fmt_u = |u: Option<CodeUsage>| {
            u.map(|u| format!("{:.4},{:.4}", u.perplexity, u.dead_share))
                .unwrap_or_else(|| ",".into())
        };
        let val_cols = vstats
            .map(|v| {
                format!(
                    "{:.6e},{:.6e},{:.6e},{},{}",
                    v.total,
                    v.expression,
                    v.jaw,
                    fmt_u(v.top),
                    fmt_u(Some(v.bottom))
                )
            })
            .unwrap_or_else(|| ",,,,,,".into());
        writeln!(
            log,
            "epoch,{},{},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{},{},{},{}",
            epoch,
            state.step,
            noam(
                state.step,
                model_config.d_model,
                train_config.lr_init,
                train_config.warmup
            ),
            sum.total / steps,
            sum.top / steps,
            sum.bottom / steps,
            sum.expression / steps,
            sum.jaw / steps,
            fmt_u(tu),
            fmt_u(Some(bu)),
            val_cols,
            restarted
        )
        .map_err(|e| io(&run.log(), e))?;
        log.flush().map_err(|e| io(&run.log(), e))?;

        save_epoch(run, &model, &optim, &mut state, val)?;
        if !opts.quiet {
            let perplexity = |u: Option<CodeUsage>| {
                u.map(|u| format!("{:.1}", u.perplexity))
                    .unwrap_or_else(|| "-".into())
            };
            eprintln!(
                "epoch {}/{}: train loss {:.4e}, val loss {}, val jaw {}, val perplexity top {} \
                 bottom {} (train {:.1}), codes restarted {restarted}",
                state.epoch,
                train_config.epochs,
                sum.total / steps,
                val.map(|v| format!("{v:.4e}"))
                    .unwrap_or_else(|| "n/a".into()),
                vstats
                    .map(|v| format!("{:.3e}", v.jaw))
                    .unwrap_or_else(|| "n/a".into()),
                perplexity(vstats.and_then(|v| v.top)),
                perplexity(vstats.map(|v| v.bottom)),
                bu.perplexity
            );
        }
    }
    Ok(state)
}

pub(crate) fn adam(c: &TrainConfig) -> ModuleOptimizer {
    AdamConfig::new()
        .with_beta_1(0.9)
        .with_beta_2(0.999)
        .with_epsilon(1e-8)
        .with_grad_clipping(c.grad_clip.map(|g| GradientClippingConfig::Norm(g as f32)))
        .init()
}

/// A fresh run: its config.json and a log with only the header.
pub(crate) fn start_run(
    run: &RunDir,
    cfg: &serde_json::Value,
    header: &str,
) -> Result<(), TrainError> {
    write_atomic(
        &run.config(),
        serde_json::to_string_pretty(cfg).expect("json").as_bytes(),
    )?;
    write_atomic(&run.log(), format!("{header}\n").as_bytes())
}

/// The run's log, for appending.
pub(crate) fn open_log(run: &RunDir) -> Result<fs::File, TrainError> {
    fs::OpenOptions::new()
        .append(true)
        .open(run.log())
        .map_err(|e| io(&run.log(), e))
}

/// Refuses a recipe that cannot train.
pub(crate) fn check_recipe(c: &TrainConfig, train_len: usize) -> Result<(), TrainError> {
    if c.batch_size == 0 {
        return Err(TrainError::Config("batch_size must be at least 1".into()));
    }
    if train_len == 0 {
        return Err(TrainError::Config("no training clips".into()));
    }
    Ok(())
}

/// Resume check: `saved[key]` (the run's config.json) must equal the current configuration.
pub(crate) fn same_config<T: serde::de::DeserializeOwned + PartialEq>(
    run: &RunDir,
    saved: &serde_json::Value,
    key: &str,
    current: &T,
    what: &str,
) -> Result<(), TrainError> {
    let saved: T = serde_json::from_value(saved[key].clone())
        .map_err(|e| resume_err(run, format!("config.json {key}: {e}")))?;
    if &saved != current {
        return Err(resume_err(
            run,
            format!("the {what} configuration differs from the run's config.json"),
        ));
    }
    Ok(())
}

/// An epoch's data order, from `(seed, epoch)` only.
pub(crate) fn epoch_order(seed: u64, epoch: usize, n: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(epoch as u64);
    order.shuffle(&mut rng);
    order
}

/// The epoch's progress bar (hidden when quiet).
pub(crate) fn epoch_bar(
    label: &str,
    epoch: usize,
    epochs: usize,
    steps: usize,
    quiet: bool,
) -> ProgressBar {
    let style = ProgressStyle::with_template(&format!(
        "{label} {{prefix}} [{{bar:30}}] {{pos}}/{{len}} {{msg}}"
    ))
    .expect("template")
    .progress_chars("=> ");
    let b = crate::progress::bar(steps, style, quiet);
    b.set_prefix(format!("{}/{epochs}", epoch + 1));
    b
}

/// A step's randomness, from `(seed, step)` only: the crop stream, and burn's global seed
/// (dropout) on the training device.
pub(crate) fn step_rng(seed: u64, step: u64, ad: &Device) -> ChaCha8Rng {
    let mut crop_rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_5eed);
    crop_rng.set_stream(step);
    ad.seed(seed.wrapping_mul(1_000_003).wrapping_add(step));
    crop_rng
}

pub(crate) fn resume_err(run: &RunDir, reason: String) -> TrainError {
    TrainError::Resume {
        path: run.root.clone(),
        reason,
    }
}

/// Reads what resuming needs: the run's config.json (`check` refuses a different model before
/// any weights are read), state.json, the last weights into `model`, the optimiser state;
/// drops log rows past the saved step.
pub(crate) fn resume_from<M: Module>(
    run: &RunDir,
    model: &mut M,
    optim: ModuleOptimizer,
    check: impl Fn(&serde_json::Value) -> Result<(), TrainError>,
) -> Result<(RunState, ModuleOptimizer), TrainError> {
    let bad = |reason: String| resume_err(run, reason);
    let saved: serde_json::Value =
        serde_json::from_slice(&fs::read(run.config()).map_err(|e| io(&run.config(), e))?)
            .map_err(|e| bad(format!("config.json: {e}")))?;
    check(&saved)?;
    let state: RunState =
        serde_json::from_slice(&fs::read(run.state()).map_err(|e| io(&run.state(), e))?)
            .map_err(|e| bad(format!("state.json: {e}")))?;
    let bytes = fs::read(run.last_model()).map_err(|e| io(&run.last_model(), e))?;
    load_model_bytes(model, bytes).map_err(|e| bad(format!("last.bpk: {e}")))?;
    let ob = fs::read(run.last_optim()).map_err(|e| io(&run.last_optim(), e))?;
    let optim = optim
        .from_bytes(Bytes::from_bytes_vec(ob))
        .map_err(|e| bad(format!("last.optim: {e:?}")))?;
    truncate_log(&run.log(), state.step)?;
    Ok((state, optim))
}

/// The end-of-epoch checkpoint: weights (and `best` when validation improved) and optimiser
/// first, then state.json, the commit point.
pub(crate) fn save_epoch<M: Module>(
    run: &RunDir,
    model: &M,
    optim: &ModuleOptimizer,
    state: &mut RunState,
    val: Option<f64>,
) -> Result<(), TrainError> {
    let mb = model_bytes(model).map_err(|e| io(&run.last_model(), e))?;
    if let Some(v) = val
        && state.best_val.is_none_or(|b| v < b)
    {
        write_atomic(&run.best_model(), &mb)?;
        state.best_val = Some(v);
        state.best_epoch = Some(state.epoch);
    }
    write_atomic(&run.last_model(), &mb)?;
    let ob = optim
        .into_bytes()
        .map_err(|e| io(&run.last_optim(), format!("{e:?}")))?;
    write_atomic(&run.last_optim(), &ob)?;
    write_atomic(
        &run.state(),
        serde_json::to_string_pretty(&state)
            .expect("json")
            .as_bytes(),
    )
}

/// Drops CSV rows written after `step` (the part of an epoch an interruption lost).
pub(crate) fn truncate_log(path: &Path, step: u64) -> Result<(), TrainError> {
    let text = fs::read_to_string(path).map_err(|e| io(path, e))?;
    let mut out = String::new();
    for (i, line) in text.lines().enumerate() {
        let keep = i == 0
            || line
                .split(',')
                .nth(2)
                .and_then(|s| s.parse::<u64>().ok())
                .is_some_and(|s| s <= step);
        if keep {
            out.push_str(line);
            out.push('\n');
        }
    }
    write_atomic(path, out.as_bytes())
}
