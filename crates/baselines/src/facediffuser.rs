//! FaceDiffuser (Stan, Haque, Yumak, MIG 2023) as BASELINES.md §3 describes it: a diffusion
//! model over the whole motion sequence whose denoiser — a two-layer GRU over
//! `[audio | noisy motion | step]` tokens — predicts the clean sample x₀ (§3.2). The speech
//! tokens are computed once per clip and reused by every denoising call (§3.7; identical in
//! evaluation mode).

use burn::module::Module;
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::gru::{Gru, GruConfig};
use burn::nn::{
    Dropout, DropoutConfig, Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig,
    PaddingConfig1d,
};
use burn::tensor::activation::{mish, relu};
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::check;
use crate::diffusion::{Sampler, Schedule};
use crate::probtalk3d::pair;

/// Where the style vector multiplies (§3.2 step 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StylePlacement {
    /// The audio tokens (ProbTalk3D's 3DMEAD variant, 43-d style).
    Tokens,
    /// The GRU's output (original / benchmark; needs GRU width = latent).
    GruOutput,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaceDiffuserConfig {
    pub speech_dim: usize,
    /// Speech features concatenated per frame (2 = pair mode on 50 Hz features).
    pub audio_ratio: usize,
    pub style_dim: usize,
    pub motion_dim: usize,
    /// L.
    pub latent: usize,
    pub gru_width: usize,
    pub gru_layers: usize,
    pub gru_dropout: f64,
    /// Diffusion steps N.
    pub steps: usize,
    pub style_placement: StylePlacement,
    pub sampler: Sampler,
    /// The GRU's initialisation: PyTorch's U(±1/√width) for every weight and bias (`true`,
    /// the reference's); `false` is burn's Xavier normal, which configurations written before
    /// this field have.
    #[serde(default)]
    pub gru_torch_init: bool,
}

impl FaceDiffuserConfig {
    /// ProbTalk3D's 3DMEAD variant (§3.1): L 256, GRU 256 × 2 (dropout 0.3), 1000 steps,
    /// style on the audio tokens, DDIM from step 99.
    pub fn new(speech_dim: usize, audio_ratio: usize, style_dim: usize, motion_dim: usize) -> Self {
        Self {
            speech_dim,
            audio_ratio,
            style_dim,
            motion_dim,
            latent: 256,
            gru_width: 256,
            gru_layers: 2,
            gru_dropout: 0.3,
            steps: 1000,
            style_placement: StylePlacement::Tokens,
            sampler: Sampler::Ddim { start: 99 },
            gru_torch_init: true,
        }
    }

    /// GRU layer `i`'s configuration, initialised as [`Self::gru_torch_init`] says.
    fn gru_layer(&self, i: usize) -> GruConfig {
        let input = if i == 0 {
            3 * self.latent
        } else {
            self.gru_width
        };
        let c = GruConfig::new(input, self.gru_width, true);
        if self.gru_torch_init {
            let k = 1.0 / (self.gru_width as f64).sqrt();
            c.with_initializer(Initializer::Uniform { min: -k, max: k })
        } else {
            c
        }
    }

    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            self.speech_dim,
            self.audio_ratio,
            self.style_dim,
            self.motion_dim,
            self.latent,
            self.gru_width,
            self.gru_layers,
        ];
        if positive.contains(&0) || self.steps < 2 {
            return Err("sizes must be positive and steps at least 2".into());
        }
        if self.style_placement == StylePlacement::GruOutput && self.gru_width != self.latent {
            return Err(format!(
                "style on the GRU output needs gru_width {} = latent {}",
                self.gru_width, self.latent
            ));
        }
        check::dropout("gru_dropout", self.gru_dropout)?;
        if let Sampler::Ddim { start } = self.sampler
            && start >= self.steps
        {
            return Err(format!(
                "DDIM start {start} is not below {} steps",
                self.steps
            ));
        }
        Ok(())
    }

    pub fn init(&self, device: &Device) -> FaceDiffuser {
        let l = self.latent;
        let style_width = match self.style_placement {
            StylePlacement::Tokens => l,
            StylePlacement::GruOutput => self.gru_width,
        };
        FaceDiffuser {
            audio_map: LinearConfig::new(self.speech_dim * self.audio_ratio, l).init(device),
            motion_map: LinearConfig::new(self.motion_dim, 2 * l).init(device),
            motion_conv: Conv1dConfig::new(1, 1, 9)
                .with_padding(PaddingConfig1d::Explicit(4, 4))
                .init(device),
            step_map: LinearConfig::new(self.steps, l).init(device),
            style: LinearConfig::new(self.style_dim, style_width)
                .with_bias(false)
                .init(device),
            norm: LayerNormConfig::new(3 * l).init(device),
            gru: (0..self.gru_layers)
                .map(|i| self.gru_layer(i).init(device))
                .collect(),
            gru_dropout: DropoutConfig::new(self.gru_dropout).init(),
            // Weights and bias 0 (§3.2 step 6): the first predictions are the template.
            out: LinearConfig::new(self.gru_width, self.motion_dim)
                .with_initializer(Initializer::Zeros)
                .init(device),
            audio_ratio: self.audio_ratio,
            steps: self.steps,
            style_placement: self.style_placement,
        }
    }
}

#[derive(Module, Debug)]
pub struct FaceDiffuser {
    pub audio_map: Linear,
    pub motion_map: Linear,
    pub motion_conv: Conv1d,
    pub step_map: Linear,
    pub style: Linear,
    pub norm: LayerNorm,
    pub gru: Vec<Gru>,
    pub gru_dropout: Dropout,
    pub out: Linear,
    pub audio_ratio: usize,
    pub steps: usize,
    #[module(skip)]
    pub style_placement: StylePlacement,
}

impl FaceDiffuser {
    /// Speech `(B, S ≥ frames·r, speech_dim)` → audio tokens `(B, frames, L)`, the style
    /// applied when it multiplies the tokens. Computed once per clip.
    pub fn audio_tokens(&self, speech: Tensor<3>, style: Tensor<2>, frames: usize) -> Tensor<3> {
        let a = self
            .audio_map
            .forward(pair(speech, self.audio_ratio, frames));
        match self.style_placement {
            StylePlacement::Tokens => a * self.style.forward(style).unsqueeze_dim(1),
            StylePlacement::GruOutput => a,
        }
    }

    /// One denoiser call: noisy motion `x_t (B, T, V)` at steps `t` (one per clip) with the
    /// clip's audio tokens `(B, T, L)` → x̂₀ `(B, T, V)` (template 0: the motion is offsets).
    pub fn denoise(
        &self,
        x_t: Tensor<3>,
        steps: &[usize],
        audio: Tensor<3>,
        style: Tensor<2>,
    ) -> Tensor<3> {
        let [b, t, _] = x_t.dims();
        let device = x_t.device();
        let m = self.motion_map.forward(x_t);
        let two_l = m.dims()[2];
        // The "conv" runs along the feature axis of each frame (§3.7, kept).
        let m = relu(
            self.motion_conv
                .forward(m.reshape([b * t, 1, two_l]))
                .reshape([b, t, two_l / 2, 2]),
        );
        // MaxPool1d(2, stride 2) along the features, then ReLU.
        let m = relu(m.max_dim(3).reshape([b, t, two_l / 2]));
        let mut one_hot = vec![0.0f32; b * self.steps];
        for (i, &s) in steps.iter().enumerate() {
            one_hot[i * self.steps + s.min(self.steps - 1)] = 1.0;
        }
        let step = mish(self.step_map.forward(Tensor::<2>::from_data(
            TensorData::new(one_hot, [b, self.steps]),
            &device,
        )))
        .unsqueeze_dim::<3>(1)
        .repeat_dim(1, t);
        let mut h = self.norm.forward(Tensor::cat(vec![audio, m, step], 2));
        for (i, gru) in self.gru.iter().enumerate() {
            if i > 0 {
                h = self.gru_dropout.forward(h);
            }
            h = gru.forward(h, None);
        }
        if self.style_placement == StylePlacement::GruOutput {
            h = h * self.style.forward(style).unsqueeze_dim(1);
        }
        self.out.forward(h)
    }

    /// `samples` motions `(frames, V)` row-major, sampled with `sampler` from `seed`, batched
    /// over the samples (one denoiser call per step for all of them). Call in evaluation mode.
    pub fn generate(
        &self,
        sampler: Sampler,
        speech: Tensor<3>,
        style: Tensor<2>,
        frames: usize,
        samples: usize,
        seed: u64,
    ) -> Vec<Vec<f32>> {
        let schedule = &Schedule::cosine(self.steps);
        let device = speech.device();
        let v = self.out.weight.dims()[1];
        let n = samples.max(1);
        let audio = self
            .audio_tokens(speech, style.clone(), frames)
            .repeat_dim(0, n);
        let style = style.repeat_dim(0, n);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let shape = [n, frames, v];
        let mut normal = |scale: f64| {
            let z = gaussian(&mut rng, n * frames * v, scale);
            Tensor::<3>::from_data(TensorData::new(z, shape), &device)
        };
        let (plan, start_scale) = sampler.plan(schedule);
        let mut x = normal(start_scale);
        for &t in &plan {
            let x0 = self.denoise(x.clone(), &vec![t; n], audio.clone(), style.clone());
            x = match sampler {
                Sampler::Ddim { .. } => schedule.ddim_step(x, x0, t),
                Sampler::Ddpm => {
                    let z = normal(1.0);
                    schedule.ddpm_step(x, x0, t, z)
                }
            };
        }
        let x = vqvae2::host(x);
        x.chunks(frames * v).map(|c| c.to_vec()).collect()
    }
}

/// `n` draws of N(0, scale²) by Box–Muller from `rng` (host-side, so a clip's samples depend
/// only on its seed, whatever else runs on the device).
pub fn gaussian(rng: &mut ChaCha8Rng, n: usize, scale: f64) -> Vec<f32> {
    let mut out = Vec::with_capacity(n + 1);
    while out.len() < n {
        let u1: f64 = rng.gen_range(f64::MIN_POSITIVE..1.0);
        let u2: f64 = rng.gen_range(0.0..1.0);
        let r = (-2.0 * u1.ln()).sqrt() * scale;
        let a = 2.0 * std::f64::consts::PI * u2;
        out.push((r * a.cos()) as f32);
        out.push((r * a.sin()) as f32);
    }
    out.truncate(n);
    out
}
