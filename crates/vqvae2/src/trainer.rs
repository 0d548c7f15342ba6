//! The trainer both stages (and any later model) share: Adam with the Noam schedule, a run
//! directory with a CSV log, atomic checkpoints every epoch (`last`, and `best` on validation
//! loss), exact resume, progress bars and per-epoch console lines. A model supplies only its
//! step and its epoch-end work through [`Task`].
//!
//! Determinism: the epoch's data order comes from `(seed, epoch)`, each step's crops and
//! dropout from `(seed, step)`, so a resumed run replays exactly what an uninterrupted one does.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamConfig, AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor};
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

pub use crate::checkpoint::*;
use crate::losses::Losses;

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("{path}: {reason}")]
    Io { path: PathBuf, reason: String },
    #[error("{path}: cannot resume: {reason}")]
    Resume { path: PathBuf, reason: String },
    #[error("configuration: {0}")]
    Config(String),
    #[error("configuration: {0}")]
    Model(#[from] crate::config::ConfigError),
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
    /// Noam `init` factor, or the constant rate.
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
    /// How the learning rate moves: `noam` (SPEC §5, vqface) or `constant` at `lr_init`
    /// (FaceFormer's Adam at 1e-4).
    pub lr_schedule: LrSchedule,
    /// The share of the run's last steps over which the rate falls linearly towards zero
    /// (a cool-down after the schedule; 0 turns it off, the reference recipe). It is a share
    /// of `epochs × steps per epoch`, so resuming with other `epochs` moves it. Not in the
    /// reference: under Noam alone the rate at the end of a short run is still ~40 % of its
    /// peak and validation loss wanders by ±5 % from epoch to epoch.
    pub cooldown: f64,
    /// Adam's β₁ and β₂ (PyTorch's 0.9, 0.999; ProbTalk3D's 0.9, 0.98).
    pub betas: [f64; 2],
    /// Adam's ε (PyTorch's 1e-8; ProbTalk3D's 1e-9).
    pub eps: f64,
    /// Decoupled weight decay: `Some(λ)` trains with AdamW (CodeTalker's and ProbTalk3D's
    /// motion priors: PyTorch's default 0.01), `None` with Adam.
    pub weight_decay: Option<f64>,
    /// Stop once validation has not improved for this many epochs (ProbTalk3D's early
    /// stopping, patience 5); `None`: every epoch is trained.
    pub patience: Option<usize>,
    /// An equal-time budget (`eval --baseline-budget`): after an epoch, stop when one more of
    /// this call's mean epoch would end past this many seconds of training in the call
    /// (`state.json`'s `out_of_time`; the epochs reached are the run's). `None`: the epoch
    /// count alone.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time_budget_s: Option<f64>,
}

/// How the learning rate moves over a run.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LrSchedule {
    #[default]
    Noam,
    Constant,
    /// `lr_init · gamma^⌊epoch / every⌋` (PyTorch's StepLR stepped once an epoch; CodeTalker's
    /// stage 1: ×0.5 every 20 epochs).
    Step {
        every: usize,
        gamma: f64,
    },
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
            lr_schedule: LrSchedule::Noam,
            cooldown: 0.0,
            betas: [0.9, 0.999],
            eps: 1e-8,
            weight_decay: None,
            patience: None,
            time_budget_s: None,
        }
    }
}

/// Whether a run with `budget` seconds stops after `epochs` epochs of this call took
/// `seconds`: one more epoch of their mean would end past the budget.
pub fn out_of_time(budget: Option<f64>, seconds: f64, epochs: usize) -> bool {
    budget.is_some_and(|b| seconds + seconds / epochs.max(1) as f64 > b)
}

/// StepLR's factor in epoch `epoch` (from 0): `gamma^⌊epoch / every⌋`.
pub fn step_decay(epoch: usize, every: usize, gamma: f64) -> f64 {
    gamma.powi((epoch / every.max(1)) as i32)
}

/// Whether a run stops early after epoch `epoch` (from 0): `patience` epochs have passed
/// since the best validation, `best` (Lightning's EarlyStopping: it stops once `patience`
/// epochs in a row did not improve).
pub fn stops_early(patience: Option<usize>, epoch: usize, best: Option<usize>) -> bool {
    match (patience, best) {
        (Some(p), Some(b)) => epoch.saturating_sub(b) >= p,
        _ => false,
    }
}

/// `lr = init · d^−0.5 · min(step^−0.5, step · warmup^−1.5)`, steps counted from 1.
pub fn noam(step: u64, d_model: usize, init: f64, warmup: u64) -> f64 {
    let s = step.max(1) as f64;
    init * (d_model as f64).powf(-0.5) * s.powf(-0.5).min(s * (warmup as f64).powf(-1.5))
}

/// The cool-down factor of `step` (from 1) in a run of `total` steps whose last `share` cool
/// down: 1 before the cool-down, then falling linearly, `1/(n+1)` at the last step for a
/// cool-down of `n` steps (never 0, so no step is wasted).
pub fn cooldown_factor(step: u64, total: u64, share: f64) -> f64 {
    let n = (total as f64 * share).round() as u64;
    if share <= 0.0 || n == 0 {
        return 1.0;
    }
    let start = total.saturating_sub(n);
    if step <= start {
        return 1.0;
    }
    let left = total.saturating_sub(step) + 1;
    (left as f64 / (n + 1) as f64).clamp(0.0, 1.0)
}

/// The loss terms of one step, as host numbers.
#[derive(Debug, Clone, Copy, Default)]
pub struct StepLoss {
    pub total: f64,
    pub top: f64,
    pub bottom: f64,
    pub expression: f64,
    pub jaw: f64,
}

impl StepLoss {
    fn of(l: &Losses) -> Self {
        Self {
            total: scalar(l.total.clone()),
            top: scalar(l.top.clone()),
            bottom: scalar(l.bottom.clone()),
            expression: scalar(l.expression.clone()),
            jaw: scalar(l.jaw.clone()),
        }
    }

    fn divided(&self, n: f64) -> Self {
        Self {
            total: self.total / n,
            top: self.top / n,
            bottom: self.bottom / n,
            expression: self.expression / n,
            jaw: self.jaw / n,
        }
    }

    fn add(&mut self, o: &StepLoss) {
        self.total += o.total;
        self.top += o.top;
        self.bottom += o.bottom;
        self.expression += o.expression;
        self.jaw += o.jaw;
    }
}

/// What an epoch's end reports: the validation loss (`best` follows it), the model's own log
/// columns after the five training-loss means, and a tail for the console line.
#[derive(Debug, Clone, Default)]
pub struct EpochReport {
    pub val: Option<f64>,
    pub columns: String,
    pub console: String,
}

impl EpochReport {
    /// A report of the validation loss alone (its one CSV column, nothing on the console).
    pub fn validation(val: Option<f64>) -> Self {
        let columns = val.map(|v| format!("{v:.6e}")).unwrap_or_default();
        Self {
            val,
            columns,
            console: String::new(),
        }
    }
}

/// How the trainer names, schedules and records a task.
#[derive(Debug, Clone)]
pub struct TaskInfo {
    /// The progress label (`"epoch"`, `"stage 2 epoch"`).
    pub label: &'static str,
    /// The CSV header: `kind,epoch,step,lr,total,top,bottom,expression,jaw,…` with the
    /// model's own columns after the nine shared ones.
    pub header: &'static str,
    /// Model width for the Noam schedule.
    pub d_model: usize,
    /// Training items per epoch.
    pub train_len: usize,
    /// What config.json records for this run: the model's configuration under `key`, the
    /// recipe under `"train"`, and whatever [`TaskInfo::also`] adds.
    pub config: serde_json::Value,
    /// The config.json entry that must describe the same model on resume.
    pub key: &'static str,
    /// Whether a saved entry under `key` is the current one, compared as the typed
    /// configuration (so that fields a saved file lacks read as their defaults).
    same: fn(&serde_json::Value, &serde_json::Value) -> bool,
    /// The configuration's name in a refusal (its type's, e.g. `Stage1Config`).
    what: String,
}

impl TaskInfo {
    /// A task training the model `config` describes, recorded under `key`, with `train`.
    pub fn new<C: Serialize + DeserializeOwned + PartialEq>(
        label: &'static str,
        header: &'static str,
        d_model: usize,
        train_len: usize,
        (key, config, train): (&'static str, &C, &TrainConfig),
    ) -> Self {
        Self {
            label,
            header,
            d_model,
            train_len,
            config: serde_json::json!({key: config, "train": train}),
            key,
            same: same_typed::<C>,
            what: config_name::<C>(key),
        }
    }

    /// Records `value` under `key` in config.json too (not checked on resume).
    pub fn also(mut self, key: &str, value: impl Serialize) -> Self {
        self.config[key] = serde_json::json!(value);
        self
    }

    /// On resume: refuses a run whose config.json (`saved`) describes another model.
    fn check(&self, run: &RunDir, saved: &serde_json::Value) -> Result<(), TrainError> {
        let key = self.key;
        match saved.get(key) {
            Some(s) if (self.same)(s, &self.config[key]) => Ok(()),
            Some(_) => Err(resume_err(
                run,
                format!(
                    "config.json {key}: it describes another {}, the configuration differs",
                    self.what
                ),
            )),
            None => Err(resume_err(run, format!("config.json has no {key} entry"))),
        }
    }
}

/// `C`'s type name without its path (`Stage1Config`), or `"{key} configuration"` for a
/// configuration kept as plain JSON.
fn config_name<C>(key: &str) -> String {
    match std::any::type_name::<C>().rsplit("::").next() {
        Some("Value") | None => format!("{key} configuration"),
        Some(short) => short.to_string(),
    }
}

/// Whether two JSON values deserialise to the same `C`.
fn same_typed<C: DeserializeOwned + PartialEq>(
    a: &serde_json::Value,
    b: &serde_json::Value,
) -> bool {
    match (C::deserialize(a), C::deserialize(b)) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

/// What a model brings to the [`fit`] loop.
pub trait Task {
    /// The trained module (on the autodiff device).
    type Model: Module;
    fn info(&self) -> TaskInfo;
    /// Once before the first step of a fresh run (data-dependent initialisation).
    fn prepare(&mut self, _model: &mut Self::Model) -> Result<(), TrainError> {
        Ok(())
    }
    /// The loss of one batch of training items; `rng` is the step's stream (crops).
    fn step(
        &mut self,
        model: &Self::Model,
        items: &[usize],
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Losses;
    /// After the optimiser step (codebook updates that are not gradient steps).
    fn after_update(&mut self, _model: &mut Self::Model, _step: u64, _rng: &mut ChaCha8Rng) {}
    /// At the end of each epoch: epoch-level updates, validation, the log columns.
    fn end_epoch(&mut self, model: &mut Self::Model, epoch: usize) -> EpochReport;
}

/// Trains (or resumes, when `opts.resume` and the run has a state) `model` — freshly initialised on
/// `ad`, the autodiff device — in `run`. The task's [`TaskInfo::config`] is written to
/// config.json on a fresh run; on resume its model entry is compared before any weights are
/// read.
///
/// The loop runs on rayon's pool ([`crate::in_pool`]), so that flex's and the host kernels'
/// parallel regions do not each wake the pool and put the calling thread to sleep.
pub fn fit<T: Task + Send>(
    run: &RunDir,
    task: &mut T,
    model: T::Model,
    train_config: &TrainConfig,
    ad: &Device,
    opts: &RunOptions,
) -> Result<RunState, TrainError> {
    crate::in_pool(|| fit_here(run, task, model, train_config, ad, opts))
}

fn fit_here<T: Task>(
    run: &RunDir,
    task: &mut T,
    mut model: T::Model,
    train_config: &TrainConfig,
    ad: &Device,
    opts: &RunOptions,
) -> Result<RunState, TrainError> {
    let info = task.info();
    check_recipe(train_config, info.train_len)?;
    fs::create_dir_all(&run.root).map_err(|e| io(&run.root, e))?;
    let mut optim = adam(train_config);
    let mut state = RunState::default();
    if opts.resume && run.state().exists() {
        (state, optim) = resume_from(run, &mut model, optim, |saved| info.check(run, saved))?;
    } else {
        // Files a killed first epoch left pending belong to no committed epoch.
        settle_pending(run, 0)?;
        start_run(run, &info.config, info.header)?;
    }
    let steps_per_epoch = info.train_len.div_ceil(train_config.batch_size);
    let mut log = TrainLog::open(run, info.header, train_config.log_every)?;
    if state.step == 0 {
        task.prepare(&mut model)?;
    }
    let schedule = Schedule {
        config: train_config,
        d_model: info.d_model,
        total_steps: (steps_per_epoch * train_config.epochs) as u64,
        steps_per_epoch,
    };
    let mut fit = Fit {
        task,
        optim,
        schedule,
        ad,
        opts,
        steps_per_epoch,
        train_len: info.train_len,
        label: info.label,
    };
    let started = std::time::Instant::now();
    let first_epoch = state.epoch;
    while state.epoch < train_config.epochs && !state.stopped_early && !state.out_of_time {
        let epoch = state.epoch;
        let sum;
        (model, sum) = fit.epoch(model, &mut state, &mut log)?;
        let Some(sum) = sum else { return Ok(state) };
        let report = fit.task.end_epoch(&mut model, epoch);
        state.epoch = epoch + 1;
        state.last_val = report.val;
        let improved = (report.val).is_some_and(|v| state.best_val.is_none_or(|b| v < b));
        let best = if improved {
            Some(epoch)
        } else {
            state.best_epoch
        };
        state.stopped_early = stops_early(train_config.patience, epoch, best);
        let seconds = started.elapsed().as_secs_f64();
        state.out_of_time =
            out_of_time(train_config.time_budget_s, seconds, epoch + 1 - first_epoch);
        let mean = sum.divided(steps_per_epoch as f64);
        let lr = fit.schedule.lr(state.step);
        log.epoch(epoch, state.step, lr, &mean, &report.columns)?;
        save_epoch(run, &model, &fit.optim, &mut state, report.val)?;
        if !opts.quiet {
            eprintln!(
                "{} {}/{}: train loss {:.4e}, val loss {}{}",
                info.label,
                state.epoch,
                train_config.epochs,
                mean.total,
                report
                    .val
                    .map(|v| format!("{v:.4e}"))
                    .unwrap_or_else(|| "n/a".into()),
                report.console
            );
        }
    }
    Ok(state)
}

/// The learning rate of a step: the recipe's schedule (Noam or constant) times its cool-down.
struct Schedule<'a> {
    config: &'a TrainConfig,
    d_model: usize,
    total_steps: u64,
    steps_per_epoch: usize,
}

impl Schedule<'_> {
    fn lr(&self, step: u64) -> f64 {
        let c = self.config;
        let base = match c.lr_schedule {
            LrSchedule::Noam => noam(step, self.d_model, c.lr_init, c.warmup),
            LrSchedule::Constant => c.lr_init,
            LrSchedule::Step { every, gamma } => {
                let epoch = (step.max(1) - 1) as usize / self.steps_per_epoch.max(1);
                c.lr_init * step_decay(epoch, every, gamma)
            }
        };
        base * cooldown_factor(step, self.total_steps, c.cooldown)
    }
}

/// What the epochs of one fit share: the task, its optimiser and schedule.
struct Fit<'a, T: Task> {
    task: &'a mut T,
    optim: ModuleOptimizer,
    schedule: Schedule<'a>,
    ad: &'a Device,
    opts: &'a RunOptions,
    steps_per_epoch: usize,
    train_len: usize,
    label: &'static str,
}

impl<T: Task> Fit<'_, T> {
    /// The steps of epoch `state.epoch` with their progress bar: the model after them and the
    /// sum of their losses, or no sum when `stop_after_steps` stopped the epoch.
    fn epoch(
        &mut self,
        mut model: T::Model,
        state: &mut RunState,
        log: &mut TrainLog,
    ) -> Result<(T::Model, Option<StepLoss>), TrainError> {
        let cfg = self.schedule.config;
        let epoch = state.epoch;
        let order = epoch_order(cfg.seed, epoch, self.train_len);
        let steps = self.steps_per_epoch;
        let bar = epoch_bar(self.label, epoch, cfg.epochs, steps, self.opts.quiet);
        let started = Instant::now();
        let mut sum = StepLoss::default();
        for chunk in order.chunks(cfg.batch_size) {
            if self.opts.stop_after_steps.is_some_and(|s| state.step >= s) {
                bar.abandon();
                return Ok((model, None));
            }
            let step = state.step + 1;
            let mut rng = step_rng(cfg.seed, step, self.ad);
            let loss = self.task.step(&model, chunk, &mut rng, self.ad);
            let lr = self.schedule.lr(step);
            let l = StepLoss::of(&loss);
            if !l.total.is_finite() {
                return Err(TrainError::Diverged {
                    step,
                    loss: l.total as f32,
                });
            }
            let grads = GradientsParams::from_grads(loss.total.backward(), &model);
            model = self.optim.step(lr, model, grads);
            state.step = step;
            self.task.after_update(&mut model, step, &mut rng);
            sum.add(&l);
            log.step(epoch, step, lr, &l)?;
            let rate = bar.position() as f64 / started.elapsed().as_secs_f64().max(1e-9);
            bar.set_message(format!("loss {:.4e} · {rate:.2} steps/s", l.total));
            bar.inc(1);
        }
        bar.finish_and_clear();
        Ok((model, Some(sum)))
    }
}

/// The run's CSV log (`log.csv`, appended): a `step` row every `every` steps and an `epoch`
/// row per epoch with the loss terms; epoch rows add the task's own columns, which step rows
/// leave empty.
struct TrainLog {
    file: fs::File,
    path: PathBuf,
    every: u64,
    empty: String,
}

impl TrainLog {
    fn open(run: &RunDir, header: &str, every: u64) -> Result<Self, TrainError> {
        let path = run.log();
        let file = fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(|e| io(&path, e))?;
        Ok(Self {
            file,
            path,
            every: every.max(1),
            empty: ",".repeat(header.split(',').count().saturating_sub(9)),
        })
    }

    fn step(&mut self, epoch: usize, step: u64, lr: f64, l: &StepLoss) -> Result<(), TrainError> {
        if !step.is_multiple_of(self.every) {
            return Ok(());
        }
        writeln!(
            self.file,
            "step,{epoch},{step},{lr:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e}{}",
            l.total, l.top, l.bottom, l.expression, l.jaw, self.empty
        )
        .map_err(|e| io(&self.path, e))
    }

    /// The epoch's row (`mean`: the mean step losses), flushed.
    fn epoch(
        &mut self,
        epoch: usize,
        step: u64,
        lr: f64,
        mean: &StepLoss,
        columns: &str,
    ) -> Result<(), TrainError> {
        writeln!(
            self.file,
            "epoch,{epoch},{step},{lr:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{columns}",
            mean.total, mean.top, mean.bottom, mean.expression, mean.jaw
        )
        .map_err(|e| io(&self.path, e))?;
        self.file.flush().map_err(|e| io(&self.path, e))
    }
}

/// A `(1,)` tensor's value.
pub fn scalar(t: Tensor<1>) -> f64 {
    t.into_scalar::<f32>() as f64
}

/// The recipe's optimiser: Adam, or AdamW with its weight decay, with the recipe's betas and
/// ε.
pub(crate) fn adam(c: &TrainConfig) -> ModuleOptimizer {
    let clip = c.grad_clip.map(|g| GradientClippingConfig::Norm(g as f32));
    let ([b1, b2], eps) = (c.betas.map(|b| b as f32), c.eps as f32);
    match c.weight_decay {
        None => AdamConfig::new()
            .with_beta_1(b1)
            .with_beta_2(b2)
            .with_epsilon(eps)
            .with_grad_clipping(clip)
            .init(),
        Some(wd) => AdamWConfig::new()
            .with_beta_1(b1)
            .with_beta_2(b2)
            .with_epsilon(eps)
            .with_weight_decay(wd as f32)
            .with_grad_clipping(clip)
            .init(),
    }
}

/// Refuses a recipe that cannot train.
pub(crate) fn check_recipe(c: &TrainConfig, train_len: usize) -> Result<(), TrainError> {
    if c.batch_size == 0 {
        return Err(TrainError::Config("batch_size must be at least 1".into()));
    }
    if train_len == 0 {
        return Err(TrainError::Config("no training clips".into()));
    }
    if let Some(b) = c.time_budget_s
        && !(b > 0.0 && b.is_finite())
    {
        return Err(TrainError::Config(format!(
            "time_budget_s {b} must be a positive number of seconds"
        )));
    }
    if !(0.0..1.0).contains(&c.cooldown) {
        return Err(TrainError::Config(format!(
            "cooldown must be a share in [0, 1), not {}",
            c.cooldown
        )));
    }
    check_optimizer(c).map_err(TrainError::Config)
}

/// The optimiser's and the step schedule's ranges, each named.
fn check_optimizer(c: &TrainConfig) -> Result<(), String> {
    if c.betas.iter().any(|b| !(0.0..1.0).contains(b)) {
        return Err(format!("betas {:?} must lie in [0, 1)", c.betas));
    }
    if !(c.eps > 0.0 && c.eps.is_finite()) {
        return Err(format!("eps {} must be positive", c.eps));
    }
    if let Some(wd) = c.weight_decay
        && !(wd >= 0.0 && wd.is_finite())
    {
        return Err(format!("weight_decay {wd} must be ≥ 0"));
    }
    if let LrSchedule::Step { every, gamma } = c.lr_schedule
        && (every == 0 || !(gamma > 0.0 && gamma <= 1.0))
    {
        return Err(format!(
            "the step schedule needs every ≥ 1 epoch and gamma in (0, 1], not every {every}, \
             gamma {gamma}"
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
