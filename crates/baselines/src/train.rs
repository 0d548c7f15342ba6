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

/// Mean squared error over all frames and dimensions, with its expression (first 100) and
/// jaw (last 3) parts when the motion is the 103 FLAME parameters (zero otherwise).
fn mse(pred: Tensor<3>, target: Tensor<3>) -> Losses {
    let [_, _, m] = target.dims();
    let sq = (pred - target).powi_scalar(2);
    let total = sq.clone().mean();
    let (expression, jaw) = if m == 103 {
        (
            sq.clone().narrow(2, 0, 100).mean(),
            sq.narrow(2, 100, 3).mean(),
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
        total += scalar(mse(pred, motion).total) * t as f64;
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
        TaskInfo {
            label: "faceformer epoch",
            header: CSV_HEADER,
            d_model: self.config.feature_dim,
            train_len: self.clips.train.len(),
        }
    }

    fn config(&self) -> serde_json::Value {
        serde_json::json!({"faceformer": self.config, "train": self.train})
    }

    fn check_config(&self, run: &RunDir, saved: &serde_json::Value) -> Result<(), TrainError> {
        let same = saved
            .get("faceformer")
            .and_then(|v| serde_json::from_value::<FaceFormerConfig>(v.clone()).ok())
            .is_some_and(|c| &c == self.config);
        if same {
            Ok(())
        } else {
            Err(TrainError::Resume {
                path: run.config(),
                reason: "it describes another FaceFormer configuration".into(),
            })
        }
    }

    /// Autoregressive training on each clip of the batch (the reference trains one clip per
    /// step); the batch's loss is the mean of its clips' losses.
    fn step(
        &mut self,
        model: &FaceFormer,
        items: &[usize],
        _rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Losses {
        let mut acc: Option<Losses> = None;
        for &i in items {
            let c = self.clips.train[i];
            let (speech, id, motion, t) = self.clips.tensors(c, device);
            let pred = model.forward_autoregressive(speech, id, t);
            let l = mse(pred, motion);
            acc = Some(match acc {
                None => l,
                Some(a) => Losses {
                    total: a.total + l.total,
                    top: a.top + l.top,
                    bottom: a.bottom + l.bottom,
                    expression: a.expression + l.expression,
                    jaw: a.jaw + l.jaw,
                },
            });
        }
        let n = items.len().max(1) as f64;
        let a = acc.expect("the trainer never gives an empty batch");
        Losses {
            total: a.total / n,
            top: a.top / n,
            bottom: a.bottom / n,
            expression: a.expression / n,
            jaw: a.jaw / n,
        }
    }

    fn end_epoch(&mut self, model: &mut FaceFormer, _epoch: usize) -> EpochReport {
        let val = validate_faceformer(&model.valid(), self.clips, self.device);
        EpochReport {
            val,
            columns: val.map(|v| format!("{v:.6e}")).unwrap_or_default(),
            console: String::new(),
        }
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
    resume: bool,
    opts: &RunOptions,
) -> Result<RunState, TrainError> {
    config.validate().map_err(TrainError::Config)?;
    clips.check(config)?;
    let ad = device.clone().autodiff();
    // Seeded initialisation (the trainer seeds every step itself).
    ad.seed(train_config.seed);
    let model = config.init(&ad);
    let mut task = FaceFormerTask {
        config,
        train: train_config,
        clips,
        device,
    };
    fit(run, &mut task, model, train_config, &ad, resume, opts)
}

/// Loads a trained FaceFormer (`last.bpk` or `best.bpk` of its run) on `device`.
pub fn load_faceformer(
    path: &std::path::Path,
    config: &FaceFormerConfig,
    device: &Device,
) -> Result<FaceFormer, TrainError> {
    let bytes = std::fs::read(path).map_err(|e| TrainError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    let mut model = config.init(device);
    vqvae2::loader::load_model_bytes(&mut model, bytes).map_err(|reason| TrainError::Io {
        path: path.to_path_buf(),
        reason,
    })?;
    Ok(model)
}
