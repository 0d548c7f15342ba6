//! ProbTalk3D (Wu, Haque, Yumak, MIG 2024) as BASELINES.md §4 describes it: a VQ-VAE motion
//! prior on 53 min–max-scaled FLAME parameters (stage 1, [`crate::prior`] with channel-major
//! code rows) and a speech + style predictor of its latents (stage 2, here), whose output is
//! quantised by the frozen codebook — drawn at temperature 0.2 over squared distances when
//! sampling — and decoded by the frozen decoder.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::Device;
use burn::tensor::Tensor;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::check;
use crate::l2l::{Front, Position, Stack, StackConfig};
use crate::prior::{MotionPrior, PriorConfig};
use crate::vq::Layout;

/// ψ's fixed min–max range and θ_jaw's (§4.1; no clipping).
pub const EXPRESSION_RANGE: (f32, f32) = (-3.0, 3.0);
pub const JAW_RANGE: (f32, f32) = (-0.1, 0.5);

/// Which FLAME parameters the model sees: the reference's 53 (ψ[0:50] ‖ θ_jaw) or all 103
/// (ψ 100 ‖ θ_jaw, BASELINES §0.7 rule 2, ψ scaled with [−3, 3] for every dimension).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Params {
    #[serde(rename = "53")]
    Reference53,
    #[serde(rename = "103")]
    All103,
}

impl Params {
    pub fn dim(self) -> usize {
        match self {
            Params::Reference53 => 53,
            Params::All103 => 103,
        }
    }

    pub fn expressions(self) -> usize {
        self.dim() - 3
    }

    /// 103 FLAME parameters per frame (ψ 100 ‖ θ_jaw 3) → the scaled model input.
    pub fn scale(self, frames103: &[f32]) -> Vec<f32> {
        let e = self.expressions();
        let (lo, hi) = EXPRESSION_RANGE;
        let (jlo, jhi) = JAW_RANGE;
        frames103
            .chunks_exact(103)
            .flat_map(|f| {
                let psi = f[..e].iter().map(move |x| (x - lo) / (hi - lo));
                let jaw = f[100..103].iter().map(move |x| (x - jlo) / (jhi - jlo));
                psi.chain(jaw)
            })
            .collect()
    }

    /// The inverse of [`Params::scale`]; ψ beyond the model's are 0 (§4.1).
    pub fn unscale(self, scaled: &[f32]) -> Vec<f32> {
        let (d, e) = (self.dim(), self.expressions());
        let (lo, hi) = EXPRESSION_RANGE;
        let (jlo, jhi) = JAW_RANGE;
        let mut out = Vec::with_capacity(scaled.len() / d * 103);
        for f in scaled.chunks_exact(d) {
            out.extend(f[..e].iter().map(|x| x * (hi - lo) + lo));
            out.extend(std::iter::repeat_n(0.0, 100 - e));
            out.extend(f[e..].iter().map(|x| x * (jhi - jlo) + jlo));
        }
        out
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProbTalk3DConfig {
    pub speech_dim: usize,
    /// Speech features per frame, concatenated (2 = the reference's "pair mode" on 50 Hz
    /// features; 1 for features at the frame rate).
    pub audio_ratio: usize,
    /// `[identity | emotion 8 | intensity 3]`.
    pub style_dim: usize,
    pub params: Params,
    pub prior: PriorConfig,
    /// Stage 2's stack (the reference: 12 blocks of the prior's width).
    pub predictor: StackConfig,
    /// Sampling temperature over squared distances.
    pub tau: f64,
}

/// The reference's code width and sampling temperature (§4.3).
pub const REFERENCE_CODE_WIDTH: usize = 128;
pub const REFERENCE_TAU: f64 = 0.2;

impl ProbTalk3DConfig {
    /// The reference's temperature per code dimension at this config's code width:
    /// `τ · width / 128`. The logit −d²/τ sums squared differences over a row's `width`
    /// values, so rows half as wide at the same τ sample twice as softly per value; this keeps
    /// the reference's sharpness for narrower codes (and is τ = 0.2 at the reference's width).
    pub fn tau_per_dimension(&self) -> f64 {
        REFERENCE_TAU * self.prior.code_width as f64 / REFERENCE_CODE_WIDTH as f64
    }

    /// The reference's sizes (§4.2–4.3): width 256, 8 heads, FFN 384, prior 6 + 6 blocks,
    /// predictor 12 blocks, 256 codes of 128 in channel-major rows, τ 0.2.
    pub fn new(speech_dim: usize, audio_ratio: usize, style_dim: usize, params: Params) -> Self {
        let stack = StackConfig {
            hidden: 256,
            heads: 8,
            ff: 384,
            layers: 6,
            position: Position::Sinusoid,
            dropout: 0.1,
        };
        Self {
            speech_dim,
            audio_ratio,
            style_dim,
            params,
            prior: PriorConfig {
                motion_dim: params.dim(),
                stack: stack.clone(),
                codes: 256,
                code_width: REFERENCE_CODE_WIDTH,
                layout: Layout::ChannelMajor,
                out_bias: false,
            },
            predictor: StackConfig {
                layers: 12,
                ..stack
            },
            tau: REFERENCE_TAU,
        }
    }

    pub fn validate(&self) -> Result<(), String> {
        self.prior.validate()?;
        self.predictor.validate()?;
        if self.predictor.hidden != self.prior.stack.hidden {
            return Err("the predictor's width must be the prior's".into());
        }
        if self.prior.motion_dim != self.params.dim() {
            return Err(format!(
                "the prior takes {} values a frame, the parameters are {}",
                self.prior.motion_dim,
                self.params.dim()
            ));
        }
        check::positive(&[
            ("speech_dim", self.speech_dim),
            ("audio_ratio", self.audio_ratio),
            ("style_dim", self.style_dim),
        ])?;
        if self.tau.is_nan() || self.tau <= 0.0 {
            return Err(format!("tau {} must be positive", self.tau));
        }
        Ok(())
    }

    pub fn init(&self, device: &Device) -> ProbTalk3D {
        let h = self.predictor.hidden;
        ProbTalk3D {
            audio_map: LinearConfig::new(self.speech_dim * self.audio_ratio, h).init(device),
            style: LinearConfig::new(self.style_dim, h)
                .with_bias(false)
                .init(device),
            front: self.predictor.init_front(device),
            predictor: self.predictor.init_stack(device),
            audio_ratio: self.audio_ratio,
        }
    }
}

/// Stage 2: speech and style → the prior's latents.
#[derive(Module, Debug)]
pub struct ProbTalk3D {
    pub audio_map: Linear,
    pub style: Linear,
    pub front: Front,
    pub predictor: Stack,
    pub audio_ratio: usize,
}

/// `(B, S, D)` features → `(B, frames, r·D)`: consecutive groups of `r` concatenated (§0.3
/// pair mode for r = 2), trimmed to `frames·r`.
pub fn pair(speech: Tensor<3>, r: usize, frames: usize) -> Tensor<3> {
    let [b, _, d] = speech.dims();
    speech.narrow(1, 0, frames * r).reshape([b, frames, r * d])
}

impl ProbTalk3D {
    /// Speech `(B, S ≥ frames·r, speech_dim)`, style `(B, style_dim)` → ẑ `(B, frames, hidden)`.
    pub fn forward(&self, speech: Tensor<3>, style: Tensor<2>, frames: usize) -> Tensor<3> {
        let a = self
            .audio_map
            .forward(pair(speech, self.audio_ratio, frames));
        let tokens = a * self.style.forward(style).unsqueeze_dim(1);
        self.predictor.forward(self.front.forward(tokens))
    }

    /// Scaled motion `(B, frames, params)`: ẑ quantised by the frozen prior's codebook —
    /// drawn at `tau` with `rng`, or nearest when `rng` is `None` — and decoded.
    pub fn generate(
        &self,
        prior: &MotionPrior,
        speech: Tensor<3>,
        style: Tensor<2>,
        frames: usize,
        tau: f64,
        rng: Option<&mut ChaCha8Rng>,
    ) -> Tensor<3> {
        let z = self.forward(speech, style, frames);
        prior.decode_latent(z, rng.map(|r| (tau, r)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temperature_per_dimension_is_the_references_at_its_width() {
        let mut c = ProbTalk3DConfig::new(4, 1, 5, Params::Reference53);
        assert_eq!(c.tau_per_dimension(), 0.2);
        c.prior.code_width = 64;
        assert!((c.tau_per_dimension() - 0.1).abs() < 1e-15);
    }
}
