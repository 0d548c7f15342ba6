//! The training objectives of CodeTalker (§2.3, §2.5), FaceDiffuser (§3.4) and ProbTalk3D
//! (§4.2, §4.3), each an [`Objective`] that [`crate::train::fit_objective`] trains through the
//! shared trainer. The frozen motion prior of a second stage is held twice: frozen on the
//! autodiff device for training steps, in evaluation mode on the plain device for validation
//! (the sane port of ProbTalk3D fault 4: no dropout inside the frozen prior, as SPEC §4 does
//! for the main model).

use burn::module::Module;
use burn::tensor::{Device, Tensor};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use vqvae2::Losses;

use crate::codetalker::{CodeTalker, CodeTalkerConfig};
use crate::diffusion::Schedule;
use crate::facediffuser::{FaceDiffuser, FaceDiffuserConfig};
use crate::prior::{MotionPrior, PriorConfig};
use crate::probtalk3d::{ProbTalk3D, ProbTalk3DConfig};
use crate::train::{Batch, Objective, ObjectiveInfo, json};

fn l1(a: Tensor<3>, b: Tensor<3>) -> Tensor<1> {
    (a - b).abs().mean()
}

fn mse(a: Tensor<3>, b: Tensor<3>) -> Tensor<1> {
    (a - b).powi_scalar(2).mean()
}

/// Huber loss, δ = 1, mean over all elements (§3.4: what the reference calls MSE).
pub fn huber(a: Tensor<3>, b: Tensor<3>) -> Tensor<1> {
    let d = (a - b).abs();
    let small = d.clone().lower_elem(1.0).float();
    let quad = d.clone().powi_scalar(2) * 0.5;
    let lin = d - 0.5;
    (quad * small.clone() + lin * (small.neg() + 1.0)).mean()
}

/// The expression and jaw parts of scaled parameter frames `(B, T, e + 3)`.
fn parts(x: Tensor<3>, e: usize) -> (Tensor<3>, Tensor<3>) {
    (x.clone().narrow(2, 0, e), x.narrow(2, e, 3))
}

fn losses(total: Tensor<1>, vq: Tensor<1>, expression: Tensor<1>, jaw: Tensor<1>) -> Losses {
    Losses {
        top: total.clone().zeros_like(),
        bottom: vq,
        total,
        expression,
        jaw,
        lip: None,
    }
}

/// Which stage-1 loss the motion prior trains with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum PriorLoss {
    /// `mean|x̂ − x| + L_vq` (§2.3).
    CodeTalker,
    /// `1.5·L_vq + 0.5·L1(ψ̂, ψ) + 0.1·L1(θ̂_jaw, θ_jaw)` on scaled values, ψ the first
    /// `expressions` dims (§4.2).
    ProbTalk3D { expressions: usize },
}

/// A baseline's training objective: its model's configuration, what its loss needs beside
/// it (the stage-1 loss, the noise schedule, the frozen motion prior), and the training crop.
pub struct Fit<C, W> {
    pub config: C,
    pub with: W,
    pub crop: Option<usize>,
}

/// Stage 1 of CodeTalker and ProbTalk3D: the motion prior (VQ autoencoder) alone.
pub type PriorObjective = Fit<PriorConfig, PriorLoss>;

impl Objective for PriorObjective {
    type Model = MotionPrior;
    const NAME: &'static str = "prior";

    fn loss(&self, m: &MotionPrior, b: &Batch, _rng: &mut ChaCha8Rng, _t: bool) -> Losses {
        let out = m.forward(b.motion.clone());
        let vq = out.quantized.loss;
        match self.with {
            PriorLoss::CodeTalker => {
                let rec = l1(out.motion, b.motion.clone());
                losses(rec.clone() + vq.clone(), vq, rec.clone(), rec.zeros_like())
            }
            PriorLoss::ProbTalk3D { expressions } => {
                let (pe, pj) = parts(out.motion, expressions);
                let (te, tj) = parts(b.motion.clone(), expressions);
                let (e, j) = (l1(pe, te), l1(pj, tj));
                let total = vq.clone() * 1.5 + e.clone() * 0.5 + j.clone() * 0.1;
                losses(total, vq, e, j)
            }
        }
    }
    fn info(&self) -> ObjectiveInfo {
        let c = &self.config;
        let sizes = (c.stack.hidden, 1, None);
        ObjectiveInfo::new(
            serde_json::json!({"model": c, "loss": self.with}),
            sizes,
            self.crop,
        )
    }
}

/// A frozen stage-1 prior on both devices.
pub struct Frozen {
    pub training: MotionPrior,
    pub valid: MotionPrior,
}

impl Frozen {
    /// `prior` (plain-device weights) frozen on `device`'s autodiff device and in eval mode.
    pub fn new(prior: &MotionPrior, device: &Device) -> Self {
        Self {
            training: prior.clone().fork(&device.clone().autodiff()).freeze(),
            valid: prior.clone().valid(),
        }
    }

    fn get(&self, training: bool) -> &MotionPrior {
        if training {
            &self.training
        } else {
            &self.valid
        }
    }
}

/// ProbTalk3D's stage 2: the speech predictor against the frozen prior's quantised latents.
pub type ProbTalk3DObjective = Fit<ProbTalk3DConfig, Frozen>;

/// CodeTalker's stage 2: the teacher-forced decoder against the frozen prior's codes.
pub type CodeTalkerObjective = Fit<CodeTalkerConfig, Frozen>;

impl Objective for ProbTalk3DObjective {
    type Model = ProbTalk3D;
    const NAME: &'static str = "probtalk3d";

    /// `L1(q(ẑ), q(z_gt)) + 0.15·L1(ψ̂) + 0.1·L1(θ̂_jaw)` (§4.3); `q(ẑ)` carries the
    /// straight-through gradient to ẑ.
    fn loss(&self, m: &ProbTalk3D, b: &Batch, _rng: &mut ChaCha8Rng, training: bool) -> Losses {
        let prior = self.with.get(training);
        let z = m.forward(b.speech.clone(), b.cond.clone(), b.frames);
        let q = prior.quantizer.quantize(z);
        let target = prior
            .quantizer
            .quantize(prior.encode(b.motion.clone()))
            .q
            .detach();
        let motion = prior.decode(q.q.clone());
        let e = self.config.params.expressions();
        let (pe, pj) = parts(motion, e);
        let (te, tj) = parts(b.motion.clone(), e);
        let latent = l1(q.q, target);
        let (e, j) = (l1(pe, te), l1(pj, tj));
        let total = latent.clone() + e.clone() * 0.15 + j.clone() * 0.1;
        losses(total, latent, e, j)
    }
    fn info(&self) -> ObjectiveInfo {
        let c = &self.config;
        let sizes = (c.predictor.hidden, c.audio_ratio, Some(c.style_dim));
        ObjectiveInfo::new(json(c), sizes, self.crop)
    }
}

impl Objective for CodeTalkerObjective {
    type Model = CodeTalker;
    const NAME: &'static str = "codetalker";

    /// `MSE(motion) + MSE(ẑ, sg(q_gt))`, teacher-forced (§2.5).
    fn loss(&self, m: &CodeTalker, b: &Batch, _rng: &mut ChaCha8Rng, training: bool) -> Losses {
        let prior = self.with.get(training);
        let out =
            m.forward_teacher_forced(prior, b.speech.clone(), b.cond.clone(), b.motion.clone());
        let target = prior.forward(b.motion.clone()).quantized.q.detach();
        let motion = mse(out.motion, b.motion.clone());
        let feature = mse(out.z, target);
        let total = motion.clone() + feature.clone();
        losses(total, feature, motion.clone(), motion.zeros_like())
    }
    fn info(&self) -> ObjectiveInfo {
        let c = &self.config;
        let sizes = (c.feature_dim, c.audio_ratio, Some(c.n_ids.max(1)));
        ObjectiveInfo::new(json(c), sizes, self.crop)
    }
}

/// FaceDiffuser: denoising of motion with a Huber loss at one random step per clip.
pub type FaceDiffuserObjective = Fit<FaceDiffuserConfig, Schedule>;

impl Objective for FaceDiffuserObjective {
    type Model = FaceDiffuser;
    const NAME: &'static str = "facediffuser";

    /// One step `t ~ U{0..N−1}` per clip, `x_t = √ᾱ_t·x₀ + √(1−ᾱ_t)·ε`, Huber(x̂₀, x₀) (§3.3–3.4).
    fn loss(&self, m: &FaceDiffuser, b: &Batch, rng: &mut ChaCha8Rng, _t: bool) -> Losses {
        let n = b.motion.dims()[0];
        let steps: Vec<usize> = (0..n)
            .map(|_| rng.gen_range(0..self.with.steps()))
            .collect();
        // ε on the training device: the trainer seeds it per step, so resumes replay it.
        let noise = b
            .motion
            .random_like(burn::tensor::Distribution::Normal(0.0, 1.0));
        let xt = self.with.q_sample(b.motion.clone(), &steps, noise);
        let audio = m.audio_tokens(b.speech.clone(), b.cond.clone(), b.frames);
        let pred = m.denoise(xt, &steps, audio, b.cond.clone());
        let total = huber(pred, b.motion.clone());
        losses(
            total.clone(),
            total.zeros_like(),
            total.clone(),
            total.zeros_like(),
        )
    }
    fn info(&self) -> ObjectiveInfo {
        let c = &self.config;
        let sizes = (c.latent, c.audio_ratio, Some(c.style_dim));
        ObjectiveInfo::new(json(c), sizes, self.crop)
    }
}
