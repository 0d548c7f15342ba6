//! Training the baselines through [`vqvae2::trainer::fit`]: the run directory, atomic
//! checkpoints, exact resume, validation-based `best`, logs and progress bars are the same as
//! vqface's; a baseline supplies only its step and its validation.

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use rand_chacha::ChaCha8Rng;

use vqvae2::Losses;
use vqvae2::trainer::{
    EpochReport, RunDir, RunOptions, RunState, Task, TaskInfo, TrainConfig, TrainError, fit, scalar,
};

use crate::faceformer::{FaceFormer, FaceFormerConfig};

/// Clips as the baselines see them (host vectors, row-major), indexed by clip: speech
/// features `(S, speech_dim)`, the motion to learn `(T, motion_dim)` (here the 103 FLAME
/// parameters), and each clip's identity one-hot.
pub struct Clips<'a> {
    pub speech: &'a [Vec<f32>],
    pub speech_dim: usize,
    pub motion: &'a [Vec<f32>],
    pub motion_dim: usize,
    pub frames: &'a [usize],
    pub identity: &'a [Vec<f32>],
    pub train: &'a [usize],
    pub val: &'a [usize],
}

impl Clips<'_> {
    fn tensors(&self, c: usize, device: &Device) -> (Tensor<3>, Tensor<2>, Tensor<3>, usize) {
        let t = self.frames[c];
        let s = self.speech[c].len() / self.speech_dim.max(1);
        let speech = Tensor::from_data(
            TensorData::new(self.speech[c].clone(), [1, s, self.speech_dim]),
            device,
        );
        let id = Tensor::from_data(
            TensorData::new(self.identity[c].clone(), [1, self.identity[c].len()]),
            device,
        );
        let motion = Tensor::from_data(
            TensorData::new(
                self.motion[c][..t * self.motion_dim].to_vec(),
                [1, t, self.motion_dim],
            ),
            device,
        );
        (speech, id, motion, t)
    }

    /// Clips padded at the end to the longest: speech `(B, S, speech_dim)`, identities
    /// `(B, n_ids)`, motion `(B, T, motion_dim)`, the frame mask `(B, T, 1)` and `T`. End
    /// padding is exact for the valid frames: the self-attention is causal and frame i's
    /// cross-attention sees only its own audio, so no valid frame ever attends to padding.
    fn batch(
        &self,
        clips: &[usize],
        ratio: usize,
        device: &Device,
    ) -> (Tensor<3>, Tensor<2>, Tensor<3>, Tensor<3>, usize) {
        let (sd, md) = (self.speech_dim.max(1), self.motion_dim);
        let t = clips.iter().map(|&c| self.frames[c]).max().unwrap_or(0);
        let s = clips
            .iter()
            .map(|&c| self.speech[c].len() / sd)
            .max()
            .unwrap_or(0)
            .max(ratio * t);
        let n = self.identity[clips[0]].len();
        let b = clips.len();
        let (mut sp, mut id, mut mo, mut mask) = (
            vec![0.0; b * s * sd],
            vec![0.0; b * n],
            vec![0.0; b * t * md],
            vec![0.0; b * t],
        );
        for (k, &c) in clips.iter().enumerate() {
            let tc = self.frames[c];
            let sc = self.speech[c].len() / sd;
            sp[k * s * sd..k * s * sd + sc * sd].copy_from_slice(&self.speech[c][..sc * sd]);
            id[k * n..(k + 1) * n].copy_from_slice(&self.identity[c]);
            mo[k * t * md..k * t * md + tc * md].copy_from_slice(&self.motion[c][..tc * md]);
            mask[k * t..k * t + tc].fill(1.0);
        }
        let t3 =
            |v: Vec<f32>, shape: [usize; 3]| Tensor::from_data(TensorData::new(v, shape), device);
        (
            t3(sp, [b, s, sd]),
            Tensor::from_data(TensorData::new(id, [b, n]), device),
            t3(mo, [b, t, md]),
            t3(mask, [b, t, 1]),
            t,
        )
    }

    /// Checks the clips agree with the model's sizes, naming the first that does not.
    pub fn check(&self, c: &FaceFormerConfig) -> Result<(), TrainError> {
        let bad = |clip: usize, why: String| {
            Err(TrainError::Config(format!(
                "baseline training clip {clip}: {why}"
            )))
        };
        for &i in self.train.iter().chain(self.val) {
            let t = self.frames[i];
            if self.motion[i].len() < t * self.motion_dim {
                return bad(
                    i,
                    format!("{} motion values for {t} frames", self.motion[i].len()),
                );
            }
            if self.speech[i].len() < t * c.audio_ratio * self.speech_dim {
                return bad(i, format!("speech shorter than {t} frames"));
            }
            if self.identity[i].len() != c.n_ids.max(1) {
                return bad(
                    i,
                    format!(
                        "identity of {} values, the model has {}",
                        self.identity[i].len(),
                        c.n_ids
                    ),
                );
            }
        }
        if self.train.is_empty() {
            return Err(TrainError::Config("no training clips".into()));
        }
        Ok(())
    }
}

/// Mean squared error over the valid frames (`mask (B, T, 1)`) and all dimensions, with its
/// expression (first 100) and jaw (last 3) parts when the motion is the 103 FLAME parameters
/// (zero otherwise).
fn mse(pred: Tensor<3>, target: Tensor<3>, mask: Tensor<3>) -> Losses {
    let [_, _, m] = target.dims();
    let frames = mask.clone().sum();
    let sq = (pred - target).powi_scalar(2) * mask;
    let mean = |x: Tensor<3>, dims: usize| x.sum() / (frames.clone() * dims as f64);
    let total = mean(sq.clone(), m);
    let (expression, jaw) = if m == 103 {
        (
            mean(sq.clone().narrow(2, 0, 100), 100),
            mean(sq.narrow(2, 100, 3), 3),
        )
    } else {
        (total.clone().zeros_like(), total.clone().zeros_like())
    };
    Losses {
        top: total.clone().zeros_like(),
        bottom: total.clone().zeros_like(),
        total,
        expression,
        jaw,
        lip: None,
    }
}

/// Teacher-forced validation loss, frame-weighted over the validation clips (BASELINES §1.4).
pub fn validate_faceformer(model: &FaceFormer, clips: &Clips, device: &Device) -> Option<f64> {
    if clips.val.is_empty() {
        return None;
    }
    let (mut total, mut n) = (0.0, 0usize);
    for &c in clips.val {
        let (speech, id, motion, t) = clips.tensors(c, device);
        let pred = model.forward_teacher_forced(speech, id, motion.clone());
        let mask = Tensor::ones([1, t, 1], device);
        total += scalar(mse(pred, motion, mask).total) * t as f64;
        n += t;
    }
    Some(total / n.max(1) as f64)
}

const CSV_HEADER: &str = "kind,epoch,step,lr,total,top,bottom,expression,jaw,val_total";

struct FaceFormerTask<'a> {
    config: &'a FaceFormerConfig,
    train: &'a TrainConfig,
    clips: &'a Clips<'a>,
    device: &'a Device,
}

impl Task for FaceFormerTask<'_> {
    type Model = FaceFormer;

    fn info(&self) -> TaskInfo {
        let model = ("faceformer", self.config, self.train);
        let len = self.clips.train.len();
        TaskInfo::new(
            "faceformer epoch",
            CSV_HEADER,
            self.config.feature_dim,
            len,
            model,
        )
    }

    fn step(
        &mut self,
        model: &FaceFormer,
        items: &[usize],
        _rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Losses {
        let clips: Vec<usize> = items.iter().map(|&i| self.clips.train[i]).collect();
        let (speech, id, motion, mask, t) =
            self.clips.batch(&clips, self.config.audio_ratio, device);
        let pred = model.forward_train(speech, id, t, self.config.incremental_training);
        mse(pred, motion, mask)
    }

    fn end_epoch(&mut self, model: &mut FaceFormer, _epoch: usize) -> EpochReport {
        let val = validate_faceformer(&model.valid(), self.clips, self.device);
        EpochReport::validation(val)
    }
}

/// Trains (or resumes) FaceFormer in `run` on `clips`; `device` is the plain device (the
/// autodiff one is derived from it).
pub fn train_faceformer(
    run: &RunDir,
    config: &FaceFormerConfig,
    train_config: &TrainConfig,
    clips: &Clips,
    device: &Device,
    opts: &RunOptions,
) -> Result<RunState, TrainError> {
    config.validate().map_err(TrainError::Config)?;
    clips.check(config)?;
    let ad = device.clone().autodiff();
    // Seeded initialisation (the trainer seeds every step itself).
    ad.seed(train_config.seed);
    let model = config.init(&ad);
    let mut task = FaceFormerTask {
        train: train_config,
        config,
        clips,
        device,
    };
    fit(run, &mut task, model, train_config, &ad, opts)
}

/// Loads a trained FaceFormer (`last.bpk` or `best.bpk` of its run) on `device`.
pub fn load_faceformer(
    path: &std::path::Path,
    config: &FaceFormerConfig,
    device: &Device,
) -> Result<FaceFormer, TrainError> {
    load_module(path, config.init(device))
}

// ---------------------------------------------------------------------------------------
// CodeTalker, FaceDiffuser, ProbTalk3D: one task shape, a different objective each.

/// A training batch of equal-length crops: speech `(B, L·r, D)`, condition `(B, n)` (identity
/// one-hot, or the 43-d style), motion `(B, L, M)`.
pub struct Batch {
    pub speech: Tensor<3>,
    pub cond: Tensor<2>,
    pub motion: Tensor<3>,
    pub frames: usize,
}

impl Clips<'_> {
    /// Checks every clip used has its motion, `ratio` speech features per frame and a
    /// condition of `cond_dim` values, naming the first that does not.
    pub fn check_sizes(&self, ratio: usize, cond_dim: Option<usize>) -> Result<(), TrainError> {
        let bad = |clip: usize, why: String| {
            Err(TrainError::Config(format!(
                "baseline training clip {clip}: {why}"
            )))
        };
        if self.train.is_empty() {
            return Err(TrainError::Config("no training clips".into()));
        }
        for &i in self.train.iter().chain(self.val) {
            let t = self.frames[i];
            if t == 0 {
                return bad(i, "no frames".into());
            }
            if self.motion[i].len() < t * self.motion_dim {
                return bad(
                    i,
                    format!("{} motion values for {t} frames", self.motion[i].len()),
                );
            }
            if self.speech[i].len() < t * ratio * self.speech_dim {
                return bad(i, format!("speech shorter than {t} frames"));
            }
            if let Some(n) = cond_dim
                && self.identity[i].len() != n
            {
                return bad(
                    i,
                    format!(
                        "condition of {} values, the model takes {n}",
                        self.identity[i].len()
                    ),
                );
            }
        }
        Ok(())
    }

    /// Crops of one length `L` = the shortest clip's frames, capped at `cap`, each from a
    /// random start (no padding: the §0.4 stacks and InstanceNorm have no masks). One clip
    /// with no cap is the whole clip, as the references train.
    pub fn crops(
        &self,
        clips: &[usize],
        ratio: usize,
        cap: Option<usize>,
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Batch {
        use rand::Rng;
        let (sd, md) = (self.speech_dim.max(1), self.motion_dim);
        let shortest = clips.iter().map(|&c| self.frames[c]).min().unwrap_or(0);
        let l = cap.map_or(shortest, |c| shortest.min(c.max(1)));
        let b = clips.len();
        let n = self.identity[clips[0]].len();
        let (mut sp, mut cond, mut mo) = (
            Vec::with_capacity(b * l * ratio * sd),
            Vec::with_capacity(b * n),
            Vec::with_capacity(b * l * md),
        );
        for &c in clips {
            let start = rng.gen_range(0..=self.frames[c] - l);
            sp.extend_from_slice(&self.speech[c][start * ratio * sd..(start + l) * ratio * sd]);
            cond.extend_from_slice(&self.identity[c]);
            mo.extend_from_slice(&self.motion[c][start * md..(start + l) * md]);
        }
        Batch {
            speech: Tensor::from_data(TensorData::new(sp, [b, l * ratio, sd]), device),
            cond: Tensor::from_data(TensorData::new(cond, [b, n]), device),
            motion: Tensor::from_data(TensorData::new(mo, [b, l, md]), device),
            frames: l,
        }
    }

    /// Clip `c` whole as a batch of one.
    pub fn whole(&self, c: usize, ratio: usize, device: &Device) -> Batch {
        let (speech, cond, motion, t) = self.tensors(c, device);
        let s = t * ratio;
        Batch {
            speech: speech.narrow(1, 0, s.min(self.speech[c].len() / self.speech_dim.max(1))),
            cond,
            motion,
            frames: t,
        }
    }
}

/// What a baseline trains against: its loss on a batch, with the model it trains.
/// What the trainer needs to know of an objective's model.
pub struct ObjectiveInfo {
    /// Saved as the run's config.json entry under [`Objective::NAME`].
    pub config: serde_json::Value,
    /// Model width for the Noam schedule.
    pub d_model: usize,
    /// Audio features per frame.
    pub audio_ratio: usize,
    /// The condition's width (`None`: not used).
    pub cond_dim: Option<usize>,
    /// Crop cap for training batches.
    pub crop: Option<usize>,
}

impl ObjectiveInfo {
    /// `sizes`: `(d_model, audio_ratio, cond_dim)`.
    pub fn new(
        config: serde_json::Value,
        sizes: (usize, usize, Option<usize>),
        crop: Option<usize>,
    ) -> Self {
        let (d_model, audio_ratio, cond_dim) = sizes;
        Self {
            config,
            d_model,
            audio_ratio,
            cond_dim,
            crop,
        }
    }
}

/// A configuration as JSON (a plain serde struct always serialises).
pub fn json(config: &impl serde::Serialize) -> serde_json::Value {
    serde_json::to_value(config).unwrap_or_default()
}

pub trait Objective: Send {
    type Model: Module;
    /// Progress label and the config.json key.
    const NAME: &'static str;
    /// The model's sizes and configuration.
    fn info(&self) -> ObjectiveInfo;
    /// The loss; `training` selects the frozen parts on the autodiff device (else the plain).
    fn loss(
        &self,
        model: &Self::Model,
        batch: &Batch,
        rng: &mut ChaCha8Rng,
        training: bool,
    ) -> Losses;
}

struct ObjectiveTask<'a, O: Objective> {
    objective: O,
    train: &'a TrainConfig,
    clips: &'a Clips<'a>,
    device: &'a Device,
}

/// Frame-weighted mean loss over the validation clips, whole, in evaluation mode; the
/// stochastic parts (FaceDiffuser's step and noise) drawn from a fixed seed.
pub fn validate<O: Objective>(
    objective: &O,
    model: &O::Model,
    clips: &Clips,
    device: &Device,
) -> Option<f64> {
    use rand::SeedableRng;
    if clips.val.is_empty() {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed);
    let (mut total, mut n) = (0.0, 0usize);
    for &c in clips.val {
        let batch = clips.whole(c, objective.info().audio_ratio, device);
        let t = batch.frames;
        total += scalar(objective.loss(model, &batch, &mut rng, false).total) * t as f64;
        n += t;
    }
    Some(total / n.max(1) as f64)
}

impl<O: Objective> Task for ObjectiveTask<'_, O> {
    type Model = O::Model;

    fn info(&self) -> TaskInfo {
        let info = self.objective.info();
        let model = (O::NAME, &info.config, self.train);
        TaskInfo::new(
            O::NAME,
            CSV_HEADER,
            info.d_model,
            self.clips.train.len(),
            model,
        )
    }

    fn step(
        &mut self,
        model: &O::Model,
        items: &[usize],
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Losses {
        let clips: Vec<usize> = items.iter().map(|&i| self.clips.train[i]).collect();
        let batch = self.clips.crops(
            &clips,
            self.objective.info().audio_ratio,
            self.objective.info().crop,
            rng,
            device,
        );
        self.objective.loss(model, &batch, rng, true)
    }

    fn end_epoch(&mut self, model: &mut O::Model, _epoch: usize) -> EpochReport {
        let valid = model.valid();
        let val = validate(&self.objective, &valid, self.clips, self.device);
        EpochReport::validation(val)
    }
}

/// Trains (or resumes) `model` (freshly initialised on the autodiff device of `device`)
/// against `objective` in `run`.
pub fn fit_objective<O: Objective>(
    run: &RunDir,
    objective: O,
    model: O::Model,
    train_config: &TrainConfig,
    clips: &Clips,
    device: &Device,
    opts: &RunOptions,
) -> Result<RunState, TrainError> {
    let ObjectiveInfo {
        audio_ratio: ratio,
        cond_dim: cond,
        ..
    } = objective.info();
    clips.check_sizes(ratio, cond)?;
    let ad = device.clone().autodiff();
    let mut task = ObjectiveTask {
        objective,
        train: train_config,
        clips,
        device,
    };
    fit(run, &mut task, model, train_config, &ad, opts)
}

/// Loads `model`'s weights (a module of the checkpoint's shape) from a `.bpk` checkpoint.
pub fn load_module<M: Module>(path: &std::path::Path, mut model: M) -> Result<M, TrainError> {
    let bytes = std::fs::read(path).map_err(|e| TrainError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    vqvae2::loader::load_model_bytes(&mut model, bytes).map_err(|reason| TrainError::Io {
        path: path.to_path_buf(),
        reason,
    })?;
    Ok(model)
}
