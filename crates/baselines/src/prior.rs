//! The discrete motion prior that CodeTalker (§2.2, stage 1) and ProbTalk3D (§4.2, stage 1)
//! share, written once: motion → Linear → LeakyReLU(0.2) → [`Front`] → §0.4 stack = z (one
//! latent per frame, no temporal downsampling) → [`Quantizer`] → [`Front`] → stack → Linear =
//! motion. The two references differ only in sizes, the positional encoding, the code-row
//! layout and the output bias, all in [`PriorConfig`].

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::leaky_relu;
use burn::tensor::{Device, Tensor};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::l2l::{Front, Stack, StackConfig};
use crate::vq::{Layout, Quantized, Quantizer, check_layout};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PriorConfig {
    /// Width of a motion frame (3·V vertex offsets, 53 or 103 parameters).
    pub motion_dim: usize,
    pub stack: StackConfig,
    /// Codebook entries and the width of one code row.
    pub codes: usize,
    pub code_width: usize,
    pub layout: Layout,
    /// Whether the output Linear has a bias (CodeTalker yes, ProbTalk3D no).
    pub out_bias: bool,
}

impl PriorConfig {
    pub fn validate(&self) -> Result<(), String> {
        self.stack.validate()?;
        check_layout(self.layout, self.stack.hidden, self.code_width)?;
        if self.motion_dim == 0 || self.codes == 0 {
            return Err("motion_dim and codes must be positive".into());
        }
        Ok(())
    }

    pub fn init(&self, device: &Device) -> MotionPrior {
        let h = self.stack.hidden;
        MotionPrior {
            encoder_in: LinearConfig::new(self.motion_dim, h).init(device),
            encoder_front: self.stack.init_front(device),
            encoder: self.stack.init_stack(device),
            quantizer: Quantizer::new(self.codes, self.code_width, self.layout, device),
            decoder_front: self.stack.init_front(device),
            decoder: self.stack.init_stack(device),
            decoder_out: LinearConfig::new(h, self.motion_dim)
                .with_bias(self.out_bias)
                .init(device),
        }
    }
}

#[derive(Module, Debug)]
pub struct MotionPrior {
    pub encoder_in: Linear,
    pub encoder_front: Front,
    pub encoder: Stack,
    pub quantizer: Quantizer,
    pub decoder_front: Front,
    pub decoder: Stack,
    pub decoder_out: Linear,
}

/// What a pass through the prior gives.
pub struct PriorOutput {
    pub motion: Tensor<3>,
    pub quantized: Quantized,
    /// The encoder's latent before quantisation, `(B, T, hidden)`.
    pub z: Tensor<3>,
}

impl MotionPrior {
    /// Motion `(B, T, motion_dim)` → z `(B, T, hidden)`.
    pub fn encode(&self, motion: Tensor<3>) -> Tensor<3> {
        let x = leaky_relu(self.encoder_in.forward(motion), 0.2);
        self.encoder.forward(self.encoder_front.forward(x))
    }

    /// Quantised latent `(B, T, hidden)` → motion `(B, T, motion_dim)`.
    pub fn decode(&self, q: Tensor<3>) -> Tensor<3> {
        self.decoder_out
            .forward(self.decoder.forward(self.decoder_front.forward(q)))
    }

    /// Encode, quantise (nearest), decode.
    pub fn forward(&self, motion: Tensor<3>) -> PriorOutput {
        let z = self.encode(motion);
        let quantized = self.quantizer.quantize(z.clone());
        PriorOutput {
            motion: self.decode(quantized.q.clone()),
            quantized,
            z,
        }
    }

    /// Quantise `z` (nearest, or drawn at temperature `tau` when given) and decode.
    pub fn decode_latent(&self, z: Tensor<3>, sample: Option<(f64, &mut ChaCha8Rng)>) -> Tensor<3> {
        let q = match sample {
            Some((tau, rng)) => self.quantizer.quantize_sampled(z, tau, rng),
            None => self.quantizer.quantize(z),
        };
        self.decode(q.q)
    }
}
