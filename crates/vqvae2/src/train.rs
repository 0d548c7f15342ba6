//! The two stages as [`Task`]s of the shared [`crate::trainer`]: stage 1 (the autoencoder, with
//! its codebook work: face statistics, k-means start, EMA updates, dead-code restarts) and
//! stage 2 (speech → the frozen stage-1 codes).
//!
//! Stage 2's frozen model is [`Module::freeze`]d on the training device — no parameter
//! requires a gradient and dropout is off, so the alignment targets are deterministic
//! (SPEC.md §4) — and only [`Stage2`]'s gradients reach the optimiser.

use std::fs;
use std::path::Path;

use burn::module::Module;
use burn::tensor::{Device, Int, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::Stage1Config;
pub use crate::loader::{load_model_bytes, model_bytes};
use crate::losses::Losses;
use crate::quantizer::{CodeUsage, usage};
use crate::stage1::{Batch, Stage1};
use crate::stage2::{Stage2, Stage2Batch, Stage2Config};
use crate::trainer::{EpochReport, Task, TaskInfo, fit, io};
pub use crate::trainer::{
    LrSchedule, RunDir, RunLock, RunOptions, RunState, TrainConfig, TrainError, cooldown_factor,
    noam, out_of_time, scalar, step_decay, stops_early, write_atomic,
};

/// Where the training data comes from. Implemented by the CLI over a corpus.
pub trait Stage1Data: Sync {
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
    /// The lip-vertex metric `(face_dim, face_dim)` row-major of the data's FLAME model (for
    /// [`Stage1Config::w_lip`]; `flame::lip_metric::vertex_metric`); `None` if the data has
    /// no FLAME model.
    fn lip_metric(&self) -> Option<Vec<f32>> {
        None
    }
}

/// Where stage-2 batches come from.
pub trait Stage2Data: Sync {
    fn train_len(&self) -> usize;
    fn train_batch(&self, items: &[usize], rng: &mut ChaCha8Rng, device: &Device) -> Stage2Batch;
    fn val_batches(&self, device: &Device) -> Vec<Stage2Batch>;
}

const CSV_HEADER: &str = "kind,epoch,step,lr,total,top,bottom,expression,jaw,top_perplexity,top_dead,bottom_perplexity,bottom_dead,val_total,val_expression,val_jaw,val_top_perplexity,val_top_dead,val_bottom_perplexity,val_bottom_dead,restarted";

/// Host codes of the valid frames of `(B, T/level)` codes.
fn valid_codes(codes: Tensor<2, Int>, lengths: &[usize], level: usize) -> Vec<usize> {
    let [_, t] = codes.dims();
    let v = codes.into_data().convert::<i64>().try_into_vec::<i64>();
    let valid = valid_frames(v.unwrap_or_default(), lengths, level, t, 1);
    valid.into_iter().map(|x| x as usize).collect()
}

/// Host rows `(N, d)` of the valid frames of latents `(B, T/level, d)`.
fn valid_rows(z: Tensor<3>, lengths: &[usize], level: usize) -> Vec<f32> {
    let [_, t, d] = z.dims();
    let v = z.into_data().convert::<f32>().try_into_vec::<f32>();
    valid_frames(v.unwrap_or_default(), lengths, level, t, d)
}

/// The rows of `(B, t, d)` values `v` that lie in each item's first `⌈length / level⌉` frames.
fn valid_frames<E: Copy>(v: Vec<E>, lengths: &[usize], level: usize, t: usize, d: usize) -> Vec<E> {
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
    if let Some(q) = model.quantizers.top.as_mut() {
        moved += q.reset_dead(&counts(top_codes, c.top_codes), recent_top, rng);
    }
    moved += model.quantizers.bottom.reset_dead(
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
pub fn validate_stage1(
    model: &Stage1,
    data: &dyn Stage1Data,
    device: &Device,
) -> Option<Validation> {
    let (mut top_codes, mut bottom_codes) = (Vec::new(), Vec::new());
    let [total, expression, jaw] = frame_mean(&data.val_batches(device), |b| {
        let out = model.forward(b);
        if let Some(c) = out.top_codes {
            top_codes.extend(valid_codes(c, &b.lengths, 16));
        }
        bottom_codes.extend(valid_codes(out.bottom_codes, &b.lengths, 8));
        let l = out.loss;
        (&b.lengths, [l.total, l.expression, l.jaw].map(scalar))
    })?;
    Some(Validation {
        total,
        expression,
        jaw,
        top: model
            .quantizers
            .top
            .as_ref()
            .map(|q| usage(&top_codes, q.codes())),
        bottom: usage(&bottom_codes, model.quantizers.bottom.codes()),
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
            match (top, z_top, &m.quantizers.top) {
                (true, Some(z), Some(q)) => {
                    rows.extend(valid_rows(q.project(z), &batch.lengths, 16))
                }
                (false, _, _) => rows.extend(valid_rows(
                    m.quantizers.bottom.project(z_bottom),
                    &batch.lengths,
                    8,
                )),
                _ => {}
            }
        }
        let d = m.quantizers.bottom.codebook.val().dims()[1];
        let count = rows.len() / d.max(1);
        (rows, count)
    };
    let steps = n.div_ceil(batch_size.max(1)).max(1) as f64;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6b6d_6561);
    let mut used = (0, 0);
    if model.quantizers.top.is_some() {
        let (rows, count) = collect(&model.valid(), true);
        if let Some(q) = model.quantizers.top.as_mut() {
            q.kmeans_init(&rows, count as f64 / steps, 20, &mut rng);
        }
        used.0 = count;
    }
    let (rows, count) = collect(&model.valid(), false);
    model
        .quantizers
        .bottom
        .kmeans_init(&rows, count as f64 / steps, 20, &mut rng);
    used.1 = count;
    used
}

/// Stage 1 as a [`Task`]: the batch's forward pass and loss; EMA codebook updates and
/// dead-code restarts between steps; validation and code usage at each epoch's end.
struct Stage1Task<'a> {
    config: &'a Stage1Config,
    train: &'a TrainConfig,
    data: &'a dyn Stage1Data,
    device: &'a Device,
    quiet: bool,
    /// This epoch's codes (valid frames), per level.
    top_codes: Vec<usize>,
    bottom_codes: Vec<usize>,
    /// Candidate latents for dead codes (with `code_reset`).
    recent_top: Vec<f32>,
    recent_bottom: Vec<f32>,
    restarted: usize,
    /// The last step's codes and latents, for the EMA update after the optimiser step.
    step_top: Vec<usize>,
    step_bottom: Vec<usize>,
    ema_rows: Option<(Vec<f32>, Vec<f32>)>,
}

impl Task for Stage1Task<'_> {
    type Model = Stage1;

    fn info(&self) -> TaskInfo {
        let model = ("model", self.config, self.train);
        TaskInfo::new(
            "epoch",
            CSV_HEADER,
            self.config.d_model,
            self.data.train_len(),
            model,
        )
    }

    fn prepare(&mut self, model: &mut Stage1) -> Result<(), TrainError> {
        let c = self.config;
        if c.normalize {
            let (mean, std) = self.data.face_stats().ok_or_else(|| {
                TrainError::Config("normalize needs training-set face statistics".into())
            })?;
            if mean.len() != c.face_dim || std.len() != c.face_dim {
                return Err(TrainError::Config(format!(
                    "face statistics have {} values, the model {}",
                    mean.len(),
                    c.face_dim
                )));
            }
            model.set_face_stats(&mean, &std);
        }
        if c.w_lip > 0.0 {
            let m = self.data.lip_metric().ok_or_else(|| {
                TrainError::Config(
                    "w_lip > 0 needs the lip-vertex metric of the data's FLAME model".into(),
                )
            })?;
            if m.len() != c.face_dim * c.face_dim || m.iter().any(|x| !x.is_finite()) {
                return Err(TrainError::Config(format!(
                    "the lip-vertex metric has {} values (finite: {}), the model needs {}",
                    m.len(),
                    m.iter().all(|x| x.is_finite()),
                    c.face_dim * c.face_dim
                )));
            }
            model.set_lip_metric(&m);
        }
        if self.train.kmeans_init {
            let (top, bottom) = kmeans_codebooks(
                model,
                self.data,
                self.train.seed,
                self.train.batch_size,
                self.device,
            );
            if !self.quiet {
                eprintln!("codebooks: k-means on {top} top and {bottom} bottom encoder outputs");
            }
        }
        Ok(())
    }

    fn step(
        &mut self,
        model: &Stage1,
        items: &[usize],
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Losses {
        let batch = self.data.train_batch(items, rng, device);
        let out = model.forward(&batch);
        self.step_top = out
            .top_codes
            .clone()
            .map(|c| valid_codes(c, &batch.lengths, 16))
            .unwrap_or_default();
        self.step_bottom = valid_codes(out.bottom_codes.clone(), &batch.lengths, 8);
        self.top_codes.extend_from_slice(&self.step_top);
        self.bottom_codes.extend_from_slice(&self.step_bottom);
        // EMA statistics come from this step's latents and codes (before the update).
        self.ema_rows = self.config.ema_decay.map(|_| {
            (
                out.z_top_code
                    .clone()
                    .map(|z| valid_rows(z.detach(), &batch.lengths, 16))
                    .unwrap_or_default(),
                valid_rows(out.z_bottom_code.clone().detach(), &batch.lengths, 8),
            )
        });
        if self.train.code_reset {
            // Candidates for dead codes: this epoch's latents (the latest batch replaces
            // a random half when the pool is full).
            let d = model.quantizers.bottom.codebook.val().dims()[1];
            pool(
                &mut self.recent_bottom,
                valid_rows(out.z_bottom_code.clone(), &batch.lengths, 8),
                d,
                rng,
            );
            if let Some(z) = out.z_top_code.clone() {
                pool(
                    &mut self.recent_top,
                    valid_rows(z, &batch.lengths, 16),
                    d,
                    rng,
                );
            }
        }
        out.loss
    }

    fn after_update(&mut self, model: &mut Stage1, step: u64, rng: &mut ChaCha8Rng) {
        let c = self.config;
        if let (Some(decay), Some((rows_top, rows_bottom))) = (c.ema_decay, self.ema_rows.take()) {
            let share = c.restart_share;
            if let Some(q) = model.quantizers.top.as_mut() {
                self.restarted += q
                    .ema_update(&rows_top, &self.step_top, decay, share, rng)
                    .restarted;
            }
            self.restarted += model
                .quantizers
                .bottom
                .ema_update(&rows_bottom, &self.step_bottom, decay, share, rng)
                .restarted;
        }
        if self.train.code_reset && step == 1 && !self.train.kmeans_init {
            // Data-dependent start: every code on an encoder output of the first batch.
            let mut rng = ChaCha8Rng::seed_from_u64(self.train.seed ^ 0xc0de);
            reset_codes(
                model,
                &[],
                &[],
                &self.recent_top,
                &self.recent_bottom,
                c,
                &mut rng,
            );
        }
    }

    fn end_epoch(&mut self, model: &mut Stage1, epoch: usize) -> EpochReport {
        let c = self.config;
        let top_codes = std::mem::take(&mut self.top_codes);
        let bottom_codes = std::mem::take(&mut self.bottom_codes);
        if self.train.code_reset {
            let mut rng = ChaCha8Rng::seed_from_u64(self.train.seed ^ 0xc0de);
            rng.set_stream(epoch as u64 + 1);
            self.restarted += reset_codes(
                model,
                &top_codes,
                &bottom_codes,
                &self.recent_top,
                &self.recent_bottom,
                c,
                &mut rng,
            );
        }
        self.recent_top.clear();
        self.recent_bottom.clear();
        let restarted = std::mem::take(&mut self.restarted);
        let vstats = validate_stage1(&model.valid(), self.data, self.device);
        let tu = model.has_top().then(|| usage(&top_codes, c.top_codes));
        let bu = usage(&bottom_codes, c.bottom_codes);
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
        let perplexity = |u: Option<CodeUsage>| {
            u.map(|u| format!("{:.1}", u.perplexity))
                .unwrap_or_else(|| "-".into())
        };
        EpochReport {
            val: vstats.map(|v| v.total),
            columns: format!(
                "{},{},{},{}",
                fmt_u(tu),
                fmt_u(Some(bu)),
                val_cols,
                restarted
            ),
            console: format!(
                ", val jaw {}, val perplexity top {} bottom {} (train {:.1}), codes restarted \
                 {restarted}",
                vstats
                    .map(|v| format!("{:.3e}", v.jaw))
                    .unwrap_or_else(|| "n/a".into()),
                perplexity(vstats.and_then(|v| v.top)),
                perplexity(vstats.map(|v| v.bottom)),
                bu.perplexity
            ),
        }
    }
}

/// Trains (or resumes) stage 1 in `run`. `device` is the plain device; training runs on its
/// autodiff decorator. Returns the final state.
pub fn train_stage1(
    run: &RunDir,
    model_config: &Stage1Config,
    train_config: &TrainConfig,
    data: &dyn Stage1Data,
    device: &Device,
    opts: &RunOptions,
) -> Result<RunState, TrainError> {
    model_config.validate()?;
    let ad = device.clone().autodiff();
    // Seeded initialisation: the same config and seed give the same starting weights.
    ad.seed(train_config.seed);
    let model = model_config.init(&ad);
    let mut task = Stage1Task {
        config: model_config,
        train: train_config,
        data,
        device,
        quiet: opts.quiet,
        top_codes: Vec::new(),
        bottom_codes: Vec::new(),
        recent_top: Vec::new(),
        recent_bottom: Vec::new(),
        restarted: 0,
        step_top: Vec::new(),
        step_bottom: Vec::new(),
        ema_rows: None,
    };
    fit(run, &mut task, model, train_config, &ad, opts)
}

/// Loads a stage-1 checkpoint into a model built from `config` on `device`.
pub fn load_stage1(
    path: &Path,
    config: &Stage1Config,
    device: &Device,
) -> Result<Stage1, TrainError> {
    load_file(path, config.init(device), "stage-1")
}

/// Reads the weight file `path` into `model` (built from the run's configuration).
fn load_file<M: Module>(path: &Path, mut model: M, what: &str) -> Result<M, TrainError> {
    let bytes = fs::read(path).map_err(|e| io(path, e))?;
    load_model_bytes(&mut model, bytes)
        .map_err(|e| io(path, format!("not a {what} checkpoint of this model: {e}")))?;
    Ok(model)
}

/// Mean validation loss (evaluation mode: arg-min codes, no dropout).
pub fn validate_stage2(
    model: &Stage2,
    frozen: &Stage1,
    data: &dyn Stage2Data,
    device: &Device,
) -> Option<f64> {
    let [total] = frame_mean(&data.val_batches(device), |b| {
        let targets = frozen.latents(&b.stage1);
        let loss = model.loss(frozen, targets, b).0.total;
        (&b.stage1.lengths, [scalar(loss)])
    })?;
    Some(total)
}

/// Means over the valid frames of all `batches` of the values `f` gives per batch (with the
/// batch's lengths): each batch weighs as many frames as it has. `None` without batches.
fn frame_mean<B, const N: usize>(
    batches: &[B],
    mut f: impl FnMut(&B) -> (&[usize], [f64; N]),
) -> Option<[f64; N]> {
    if batches.is_empty() {
        return None;
    }
    let (mut sums, mut frames) = ([0.0; N], 0.0);
    for b in batches {
        let (lengths, values) = f(b);
        let n = lengths.iter().sum::<usize>() as f64;
        for (s, v) in sums.iter_mut().zip(values) {
            *s += v * n;
        }
        frames += n;
    }
    Some(sums.map(|s| s / frames.max(1.0)))
}

const CSV_HEADER_STAGE2: &str =
    "kind,epoch,step,lr,total,top,bottom,expression,jaw,top_perplexity,bottom_perplexity,val_total";

/// Stage 2 as a [`Task`]: the frozen stage-1 model gives the alignment targets.
struct Stage2Task<'a> {
    stage1_config: &'a Stage1Config,
    config: &'a Stage2Config,
    train: &'a TrainConfig,
    data: &'a dyn Stage2Data,
    device: &'a Device,
    frozen_ad: Stage1,
    frozen_valid: Stage1,
    top_codes: Vec<usize>,
    bottom_codes: Vec<usize>,
}

impl Task for Stage2Task<'_> {
    type Model = Stage2;

    fn info(&self) -> TaskInfo {
        let d_model = self.stage1_config.d_model;
        let model = ("stage2", self.config, self.train);
        TaskInfo::new(
            "stage 2 epoch",
            CSV_HEADER_STAGE2,
            d_model,
            self.data.train_len(),
            model,
        )
        .also("stage1", self.stage1_config)
    }

    fn step(
        &mut self,
        model: &Stage2,
        items: &[usize],
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Losses {
        let batch = self.data.train_batch(items, rng, device);
        let targets = self.frozen_ad.latents(&batch.stage1);
        // Text dropout draws from the step's stream only when it is on (runs without it
        // draw exactly what they drew before).
        let keep = (self.config.text_dropout > 0.0).then(|| {
            use rand::Rng;
            let k: Vec<f32> = items
                .iter()
                .map(|_| f32::from(u8::from(!rng.gen_bool(self.config.text_dropout))))
                .collect();
            Tensor::<2>::from_data(TensorData::new(k, [items.len(), 1]), device)
        });
        let (loss, out) = model.loss_with(&self.frozen_ad, targets, &batch, keep);
        self.top_codes.extend(out.top_codes.unwrap_or_default());
        self.bottom_codes.extend(out.bottom_codes);
        loss
    }

    fn end_epoch(&mut self, model: &mut Stage2, _epoch: usize) -> EpochReport {
        let top_codes = std::mem::take(&mut self.top_codes);
        let bottom_codes = std::mem::take(&mut self.bottom_codes);
        let val = validate_stage2(&model.valid(), &self.frozen_valid, self.data, self.device);
        let tp = if top_codes.is_empty() {
            String::new()
        } else {
            format!(
                "{:.4}",
                usage(&top_codes, self.stage1_config.top_codes).perplexity
            )
        };
        let bp = usage(&bottom_codes, self.stage1_config.bottom_codes).perplexity;
        EpochReport {
            val,
            columns: format!(
                "{tp},{bp:.4},{}",
                val.map(|v| format!("{v:.6e}")).unwrap_or_default()
            ),
            console: String::new(),
        }
    }
}

/// A trained stage 1 (plain-device weights) with its configuration: what stage 2 learns the
/// codes of, frozen.
#[derive(Debug, Clone, Copy)]
pub struct FrozenStage1<'a> {
    pub config: &'a Stage1Config,
    pub model: &'a Stage1,
}

/// Trains (or resumes) stage 2 in `run` against the frozen `stage1`.
pub fn train_stage2(
    run: &RunDir,
    stage1: FrozenStage1<'_>,
    config: &Stage2Config,
    train_config: &TrainConfig,
    data: &dyn Stage2Data,
    device: &Device,
    opts: &RunOptions,
) -> Result<RunState, TrainError> {
    let FrozenStage1 {
        config: stage1_config,
        model: stage1,
    } = stage1;
    config.validate(stage1_config)?;
    let ad = device.clone().autodiff();
    let mut task = Stage2Task {
        stage1_config,
        config,
        train: train_config,
        data,
        device,
        frozen_ad: stage1.clone().fork(&ad).freeze(),
        frozen_valid: stage1.valid(),
        top_codes: Vec::new(),
        bottom_codes: Vec::new(),
    };
    ad.seed(train_config.seed);
    let model = config.init(stage1_config, &ad);
    fit(run, &mut task, model, train_config, &ad, opts)
}

/// Loads a stage-2 checkpoint into a model built from the configs.
pub fn load_stage2(
    path: &Path,
    stage1_config: &Stage1Config,
    config: &Stage2Config,
    device: &Device,
) -> Result<Stage2, TrainError> {
    load_file(path, config.init(stage1_config, device), "stage-2")
}
