//! CodeTalker (Xing et al., CVPR 2023) as BASELINES.md §2 describes it: a VQ autoencoder on
//! motion whose frames are 16 face components quantised against one 256-code codebook (stage
//! 1, [`crate::prior`] with frame-major rows and the reference's constant positional
//! encoding), and a FaceFormer-like autoregressive predictor of those features from speech
//! (stage 2, here), decoded by the frozen stage-1 decoder. Module names mirror the reference's.

use burn::module::Module;
use burn::nn::{Dropout, DropoutConfig, Initializer, Linear, LinearConfig};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::faceformer::{DecoderLayer, check_decoder, decoder_biases, tensor3};
use crate::l2l::{Position, StackConfig};
use crate::prior::{MotionPrior, PriorConfig};
use crate::vq::Layout;
use crate::{check, periodic};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CodeTalkerConfig {
    pub speech_dim: usize,
    /// Audio features per face frame in the alignment mask (2 = 50 Hz at 25 fps).
    pub audio_ratio: usize,
    pub n_ids: usize,
    pub motion_dim: usize,
    pub prior: PriorConfig,
    /// Stage 2's decoder width, heads, layers (post-LN, FFN 2d, ReLU) and PPE period.
    pub feature_dim: usize,
    pub heads: usize,
    pub layers: usize,
    pub period: usize,
    pub dropout: f64,
    /// Decode only the last this many frames for the autoregressive feedback (BASELINES §2.7
    /// fault 4: an approximate fast mode); `None` re-decodes the whole prefix at every step
    /// as the reference does. The output is one full decode either way.
    #[serde(default)]
    pub feedback_window: Option<usize>,
    /// The style embedding's initialisation: the reference's `nn.Embedding` draws N(0, 1)
    /// (`true`); `false` is a Linear layer's U(±1/√n), about 10× smaller, which configurations
    /// written before this field have.
    #[serde(default)]
    pub style_normal_init: bool,
}

impl CodeTalkerConfig {
    /// The VOCASET/3DMEAD-benchmark sizes (§2.2, §2.4): prior width 1024, 8 heads, FFN 1536,
    /// 6 + 6 blocks, 16 components of 64 against 256 codes, the constant PE of fault 1;
    /// stage 2 d 1024, 4 heads, 6 layers, period 25.
    pub fn new(speech_dim: usize, audio_ratio: usize, n_ids: usize, motion_dim: usize) -> Self {
        Self {
            prior: PriorConfig {
                motion_dim,
                stack: StackConfig {
                    hidden: 1024,
                    heads: 8,
                    ff: 1536,
                    layers: 6,
                    position: Position::Constant,
                    dropout: 0.1,
                },
                codes: 256,
                code_width: 64,
                layout: Layout::FrameMajor,
                out_bias: true,
            },
            feature_dim: 1024,
            heads: 4,
            layers: 6,
            period: 25,
            dropout: 0.1,
            feedback_window: None,
            style_normal_init: true,
            speech_dim,
            audio_ratio,
            n_ids,
            motion_dim,
        }
    }

    pub fn validate(&self) -> Result<(), String> {
        self.prior.validate()?;
        if self.prior.motion_dim != self.motion_dim {
            return Err("the prior's motion_dim must be the model's".into());
        }
        check::positive(&[("layers", self.layers)])?;
        let (d, h, s) = (self.feature_dim, self.heads, self.speech_dim);
        check_decoder(d, h, s, self.audio_ratio, self.period, self.dropout)
    }

    /// The style embedding: a bias-free Linear on the identity one-hot, initialised as
    /// [`Self::style_normal_init`] says.
    fn style_layer(&self) -> LinearConfig {
        let c = LinearConfig::new(self.n_ids.max(1), self.feature_dim).with_bias(false);
        if self.style_normal_init {
            c.with_initializer(Initializer::Normal {
                mean: 0.0,
                std: 1.0,
            })
        } else {
            c
        }
    }

    pub fn init(&self, device: &Device) -> CodeTalker {
        let d = self.feature_dim;
        CodeTalker {
            audio_feature_map: LinearConfig::new(self.speech_dim, d).init(device),
            // An embedding indexed by the one-hot's argmax is a bias-free Linear on the one-hot.
            learnable_style_emb: self.style_layer().init(device),
            vertice_mapping: LinearConfig::new(self.motion_dim, d).init(device),
            transformer_decoder: (0..self.layers)
                .map(|_| DecoderLayer::new(d, self.heads, self.dropout, device))
                .collect(),
            // Zero-initialised, no bias (§2.4).
            feat_map: LinearConfig::new(d, self.prior.stack.hidden)
                .with_bias(false)
                .with_initializer(Initializer::Zeros)
                .init(device),
            feedback_window: self.feedback_window.unwrap_or(0),
            ppe_dropout: DropoutConfig::new(self.dropout).init(),
            heads: self.heads,
            period: self.period,
            audio_ratio: self.audio_ratio,
        }
    }
}

/// Stage 2.
#[derive(Module, Debug)]
pub struct CodeTalker {
    pub audio_feature_map: Linear,
    pub learnable_style_emb: Linear,
    pub vertice_mapping: Linear,
    pub transformer_decoder: Vec<DecoderLayer>,
    pub feat_map: Linear,
    /// 0: the whole prefix.
    pub feedback_window: usize,
    pub ppe_dropout: Dropout,
    pub heads: usize,
    pub period: usize,
    pub audio_ratio: usize,
}

/// What a teacher-forced pass gives: the predicted features ẑ and the decoded motion.
pub struct CodeTalkerOutput {
    pub z: Tensor<3>,
    pub motion: Tensor<3>,
}

impl CodeTalker {
    /// The decoder over `tokens (B, T, d)` (PPE added here) and audio memory `(B, S, d)` →
    /// ẑ `(B, T, hidden)`.
    fn features(&self, tokens: Tensor<3>, audio: Tensor<3>) -> Tensor<3> {
        let [_, t, d] = tokens.dims();
        let s = audio.dims()[1];
        let device = tokens.device();
        let pe = tensor3(periodic::ppe(t, d, self.period), [1, t, d], &device);
        let (self_bias, memory_bias) =
            decoder_biases(self.heads, self.period, self.audio_ratio, t, s, &device);
        let mut x = self.ppe_dropout.forward(tokens + pe);
        for layer in &self.transformer_decoder {
            x = layer.forward(x, audio.clone(), self_bias.clone(), memory_bias.clone());
        }
        self.feat_map.forward(x)
    }

    fn style(&self, identity: Tensor<2>) -> Tensor<3> {
        self.learnable_style_emb.forward(identity).unsqueeze_dim(1)
    }

    /// Teacher forcing (§2.5): inputs are the ground-truth offsets shifted by one, the first a
    /// zero offset. `speech (B, S, speech_dim)`, `identity (B, n_ids)`, `target (B, T, V)`.
    pub fn forward_teacher_forced(
        &self,
        prior: &MotionPrior,
        speech: Tensor<3>,
        identity: Tensor<2>,
        target: Tensor<3>,
    ) -> CodeTalkerOutput {
        let [b, t, v] = target.dims();
        let shifted = Tensor::cat(
            vec![
                Tensor::zeros([b, 1, v], &target.device()),
                target.narrow(1, 0, t.saturating_sub(1)),
            ],
            1,
        );
        let tokens = self.vertice_mapping.forward(shifted) + self.style(identity);
        let z = self.features(tokens, self.audio_feature_map.forward(speech));
        let motion = prior.decode(prior.quantizer.quantize(z.clone()).q);
        CodeTalkerOutput { z, motion }
    }

    /// Inference (§2.6): for each frame the decoder runs over the prefix, all prefix features
    /// are quantised and decoded by the non-causal stage-1 decoder (a single frame duplicated
    /// to two first), and the decoded last frame is fed back; the output is the final
    /// features quantised and decoded in one pass. `(1, frames, V)`. Deterministic.
    pub fn generate(
        &self,
        prior: &MotionPrior,
        speech: Tensor<3>,
        identity: Tensor<2>,
        frames: usize,
    ) -> Tensor<3> {
        let mut nearest = |z| prior.quantizer.quantize(z).q;
        self.generate_by(prior, speech, identity, frames, &mut nearest)
    }

    /// CodeTalker-ND's inference (§2.7 item 7), on a model trained as CodeTalker: the same
    /// loop with every quantisation — the fed-back prefixes' and the output's — drawing each
    /// face component's code from `softmax(−d²/τ)` over squared distances (frame-major rows,
    /// the trained layout: sampling at inference only). `(1, frames, V)`.
    pub fn generate_sampled(
        &self,
        prior: &MotionPrior,
        (speech, identity): (Tensor<3>, Tensor<2>),
        frames: usize,
        tau: f64,
        rng: &mut impl rand::Rng,
    ) -> Tensor<3> {
        let mut sampled = |z| prior.quantizer.quantize_sampled(z, tau, rng).q;
        self.generate_by(prior, speech, identity, frames, &mut sampled)
    }

    /// The inference loop of [`Self::generate`] with `quantize` giving the quantised latent.
    fn generate_by(
        &self,
        prior: &MotionPrior,
        speech: Tensor<3>,
        identity: Tensor<2>,
        frames: usize,
        quantize: &mut dyn FnMut(Tensor<3>) -> Tensor<3>,
    ) -> Tensor<3> {
        let audio = self.audio_feature_map.forward(speech);
        let style = self.style(identity);
        let mut tokens = style.clone();
        let mut z = None;
        for i in 0..frames {
            let zi = self.features(tokens.clone(), audio.clone());
            if i + 1 < frames {
                let from = if self.feedback_window > 0 {
                    (i + 1).saturating_sub(self.feedback_window)
                } else {
                    0
                };
                let prefix = zi.clone().narrow(1, from, i + 1 - from);
                let prefix = if prefix.dims()[1] == 1 {
                    prefix.repeat_dim(1, 2)
                } else {
                    prefix
                };
                let n = prefix.dims()[1];
                let decoded = prior.decode(quantize(prefix));
                let last = decoded.narrow(1, n - 1, 1);
                tokens = Tensor::cat(
                    vec![tokens, self.vertice_mapping.forward(last) + style.clone()],
                    1,
                );
            }
            z = Some(zi);
        }
        match z {
            Some(z) if frames > 1 => prior.decode(quantize(z)),
            Some(z) => {
                let d = prior.decode(quantize(z.repeat_dim(1, 2)));
                d.narrow(1, 1, 1)
            }
            None => Tensor::zeros(
                [1, 0, self.vertice_mapping.weight.dims()[0]],
                &style.device(),
            ),
        }
    }
}
