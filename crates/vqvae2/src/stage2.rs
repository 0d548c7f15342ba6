//! Stage 2: speech (and text, identity) → codes of the **frozen** stage-1 codebooks → the
//! **frozen** stage-1 decoder (SPEC.md §4).
//!
//! Only [`Stage2`]'s own parameters are trained: the frozen stage-1 model is a separate value,
//! its parameters marked as not requiring gradients, so the optimiser never sees them.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Device, Int, Tensor, TensorData};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::blocks::{Masks, Text, pad_time, to_channels};
use crate::config::{ConfigError, Stage1Config};
use crate::encoder::{BottomLevel, Encoder, TopLevel, down_path};
use crate::losses::{LossWeights, Losses, face_losses, masked_mse};
use crate::quantizer::Quantizer;
use crate::stage1::{Batch, Stage1};
use crate::transformer::TransformerConfig;

/// Stage-2 settings; width, condition sizes and variant come from the stage-1 model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Stage2Config {
    /// Speech feature width (768 for HuBERT-Base).
    pub speech_dim: usize,
    pub top_layers: usize,
    pub bottom_layers: usize,
    pub n_heads: usize,
    /// Sampling temperature on plain distances at test time.
    pub tau: f64,
    /// Loss weights of the latent alignment (`top`, `bottom`) and face (`expression`, `jaw`)
    /// terms (run files holding the older `[top, bottom, expression, jaw]` array still load).
    pub weights: LossWeights,
    /// Share of training items whose sentence the stage-2 encoder does not see (a zero text
    /// embedding; the frozen decoder still gets the sentence), so that the same model also
    /// predicts latents from speech and identity alone (0: the reference, off).
    pub text_dropout: f64,
    /// Guidance on the sentence at generation (classifier-free guidance on the latents):
    /// `z = z_∅ + g · (z_text − z_∅)`, with `z_∅` the latents without the sentence, at both
    /// levels before the code search. 1 is the reference (one pass, no guidance); above 1 it
    /// strengthens what the sentence changes. Needs a model trained with `text_dropout`.
    pub guidance: f64,
}

impl Default for Stage2Config {
    fn default() -> Self {
        Self {
            speech_dim: 768,
            top_layers: 6,
            bottom_layers: 4,
            n_heads: 8,
            tau: 0.2,
            weights: LossWeights {
                top: 0.2,
                bottom: 0.1,
                expression: 6.0,
                jaw: 8.0,
                lip: 0.0,
            },
            text_dropout: 0.0,
            guidance: 1.0,
        }
    }
}

impl Stage2Config {
    pub fn with_speech_dim(mut self, d: usize) -> Self {
        self.speech_dim = d;
        self
    }

    /// Fewer layers for the `tiny`/`quick` presets.
    pub fn preset(preset: crate::config::Preset) -> Self {
        use crate::config::Preset;
        match preset {
            Preset::Paper => Self::default(),
            // Without the lip-vertex term: stage 2 learns stage 1's latents and decodes through
            // its frozen decoder, and the term changed nothing there beyond what runs of one
            // recipe move (README "The lip-vertex term").
            Preset::Quick => Self {
                top_layers: 2,
                bottom_layers: 2,
                n_heads: 4,
                ..Self::default()
            },
            Preset::Tiny => Self {
                top_layers: 1,
                bottom_layers: 1,
                n_heads: 2,
                ..Self::default()
            },
        }
    }

    pub fn validate(&self, s1: &Stage1Config) -> Result<(), ConfigError> {
        if self.speech_dim == 0 {
            return Err(ConfigError::SpeechDim);
        }
        if self.n_heads == 0 || !s1.d_model.is_multiple_of(self.n_heads) {
            return Err(ConfigError::Stage2Heads {
                d_model: s1.d_model,
                n_heads: self.n_heads,
            });
        }
        if self.tau <= 0.0 {
            return Err(ConfigError::Tau);
        }
        crate::config::share("text_dropout", self.text_dropout)?;
        crate::config::weight("guidance", self.guidance)?;
        crate::config::weight("weights.lip", self.weights.lip)?;
        if self.weights.lip > 0.0 && s1.w_lip == 0.0 {
            return Err(ConfigError::LipWithoutMetric(self.weights.lip));
        }
        if self.guidance != 1.0 && self.text_dropout == 0.0 {
            return Err(ConfigError::GuidanceWithoutDropout(self.guidance));
        }
        Ok(())
    }

    pub fn init(&self, s1: &Stage1Config, device: &Device) -> Stage2 {
        let d = s1.d_model;
        let top = s1.variant.uses_top();
        let fusion = || s1.fusion(device);
        let transformer =
            |layers: usize| TransformerConfig::of(s1, layers, self.n_heads).init(device);
        let speech_proj = LinearConfig::new(self.speech_dim, d).init(device);
        let mut encoder = Encoder {
            down: down_path(d, d, device),
            top: top.then(|| TopLevel::new(d, fusion, || transformer(self.top_layers), device)),
            bottom: BottomLevel::new(d, top, fusion, || transformer(self.bottom_layers), device),
        };
        encoder.set_norm(s1.norm);
        Stage2 {
            speech_proj,
            encoder,
            weights: self.weights,
            guidance: self.guidance,
        }
    }
}

/// The stage-2 model (its trainable part): the speech projection and an [`Encoder`] of the
/// same form as stage 1's, whose latents pick codes of the frozen stage-1 codebooks.
#[derive(Module, Debug)]
pub struct Stage2 {
    /// `Linear(D_speech → d)`.
    pub speech_proj: Linear,
    /// Speech `(B, d, T)` → `z_top (B, T/16, d)`, `z_bottom (B, T/8, d)`.
    pub encoder: Encoder,
    #[module(skip)]
    pub weights: LossWeights,
    /// [`Stage2Config::guidance`].
    #[module(skip)]
    pub guidance: f64,
}

/// One stage-2 batch: speech features aligned to face frames `(B, T, D_speech)` plus the
/// stage-1 batch of the same clips (face, lengths, identity, text).
#[derive(Debug, Clone)]
pub struct Stage2Batch {
    pub speech: Tensor<3>,
    pub stage1: Batch,
}

/// How codes are chosen.
pub enum Codes<'a, R: Rng> {
    /// Nearest code (training).
    ArgMin,
    /// `multinomial(softmax(−dist / τ))` (test time), one random stream per batch item.
    Sample { tau: f64, rngs: &'a mut [R] },
}

#[derive(Debug, Clone)]
pub struct Stage2Output {
    /// `(B, T, 103)` generated parameters (unpadded length).
    pub face: Tensor<3>,
    pub z_top: Option<Tensor<3>>,
    pub z_bottom: Tensor<3>,
    pub top_codes: Option<Vec<usize>>,
    pub bottom_codes: Vec<usize>,
}

fn quantize<R: Rng>(
    q: &Quantizer,
    z: Tensor<3>,
    codes: &mut Codes<'_, R>,
) -> (Tensor<3>, Vec<usize>) {
    let [b, t, d] = z.dims();
    let device = z.device();
    let flat = z.clone().reshape([b * t, d]);
    let idx: Vec<usize> = match codes {
        Codes::ArgMin => crate::host_codes(q.nearest(flat)),
        Codes::Sample { tau, rngs } => q.sample_per_item(flat, *tau, rngs),
    };
    let ids: Vec<i64> = idx.iter().map(|&i| i as i64).collect();
    let indices = Tensor::<2, Int>::from_data(TensorData::new(ids, [b, t]), &device);
    // The quantizer's own straight-through path: the code's value, the gradient of z through
    // the lookup's projection (with the low-dimensional lookup the code is compared in the
    // projected space, so that is where the straight-through copy belongs).
    let valid = Tensor::<3>::ones([b, t, 1], &device);
    (q.quantize_with(z, indices, &valid, 0.0).q, idx)
}

/// What stage 2 is conditioned on: the identity, the sentence its encoder sees and the one the
/// frozen decoder sees (they differ under text dropout), and the guidance scale, if any.
struct Condition<'a> {
    identity: &'a Tensor<2>,
    encoder_text: &'a Text,
    decoder_text: &'a Text,
    guidance: Option<f64>,
}

impl Stage2 {
    /// Speech → codes → frozen decoder. `speech (B, T, D)`, lengths, identity, text →
    /// `(B, T, 103)`; with [`Stage2Config::guidance`] ≠ 1, the guided latents.
    pub fn forward<R: Rng>(
        &self,
        frozen: &Stage1,
        speech: Tensor<3>,
        lengths: &[usize],
        identity: &Tensor<2>,
        text: impl Into<Text>,
        codes: Codes<'_, R>,
    ) -> Stage2Output {
        let text = text.into();
        let guidance = (self.guidance != 1.0).then_some(self.guidance);
        let cond = Condition {
            identity,
            encoder_text: &text,
            decoder_text: &text,
            guidance,
        };
        self.forward_with(frozen, speech, lengths, cond, codes)
    }

    /// [`Self::forward`] with the encoder's sentence apart from the decoder's (text dropout)
    /// and the guidance given.
    fn forward_with<R: Rng>(
        &self,
        frozen: &Stage1,
        speech: Tensor<3>,
        lengths: &[usize],
        cond: Condition<'_>,
        mut codes: Codes<'_, R>,
    ) -> Stage2Output {
        let Condition {
            identity,
            encoder_text,
            decoder_text,
            guidance,
        } = cond;
        let [b, t, _] = speech.dims();
        let device = speech.device();
        let tp = Stage1::padded_len(t);
        let lengths: Vec<usize> = lengths.iter().map(|&l| l.min(t)).collect();
        let masks = Masks::new(&lengths, tp, &device);
        let x = masks
            .frames()
            .fill_padding(to_channels(pad_time(self.speech_proj.forward(speech), tp))); // (B, d, T)
        let null = guidance.map(|g| (g, encoder_text.zeros_like()));
        // z_∅ + g (z_text − z_∅), the text's part scaled by g.
        let guide = |z: Tensor<3>, z_null: Tensor<3>, g: f64| z_null.clone() + (z - z_null) * g;
        let f_bottom = self.encoder.down(x, &masks);
        let mut z_top = self
            .encoder
            .top_level(f_bottom.clone(), &masks, identity, encoder_text);
        if let (Some((g, null_text)), Some(z)) = (&null, &z_top) {
            let z_null = self
                .encoder
                .top_level(f_bottom.clone(), &masks, identity, null_text);
            z_top = z_null.map(|zn| guide(z.clone(), zn, *g));
        }
        let (q_top, top_codes) = match (&z_top, &frozen.quantizers.top) {
            (Some(z), Some(quant)) => {
                let (q, idx) = quantize(quant, z.clone(), &mut codes);
                (Some(q), Some(idx))
            }
            _ => (None, None),
        };
        let mut z_bottom = self.encoder.bottom(
            f_bottom.clone(),
            q_top.as_ref(),
            &masks,
            identity,
            encoder_text,
        );
        if let Some((g, null_text)) = &null {
            let z_null = self
                .encoder
                .bottom(f_bottom, q_top.as_ref(), &masks, identity, null_text);
            z_bottom = guide(z_bottom, z_null, *g);
        }
        let (q_bottom, bottom_codes) =
            quantize(&frozen.quantizers.bottom, z_bottom.clone(), &mut codes);
        let y = (frozen.decoder).forward(q_top.as_ref(), &q_bottom, &masks, identity, decoder_text);
        let face_p = frozen.denormalize(y);
        let fd = face_p.dims()[2];
        Stage2Output {
            face: face_p.slice([0..b, 0..t, 0..fd]),
            z_top,
            z_bottom,
            top_codes,
            bottom_codes,
        }
    }

    /// The stage-2 loss against the frozen encoder's latents of the same clips.
    /// `frozen` runs with gradients off; `targets` are its latents in evaluation mode.
    pub fn loss(
        &self,
        frozen: &Stage1,
        targets: (Option<Tensor<3>>, Tensor<3>),
        batch: &Stage2Batch,
    ) -> (Losses, Stage2Output) {
        self.loss_with(frozen, targets, batch, None)
    }

    /// [`Self::loss`] with text dropout: `keep (B, 1)` is 0 for the items whose sentence the
    /// encoder does not see (the decoder sees every item's). No guidance in training.
    pub fn loss_with(
        &self,
        frozen: &Stage1,
        targets: (Option<Tensor<3>>, Tensor<3>),
        batch: &Stage2Batch,
        keep: Option<Tensor<2>>,
    ) -> (Losses, Stage2Output) {
        let b1 = &batch.stage1;
        let decoder_text = Text::Clip(b1.text.clone());
        let encoder_text = match keep {
            Some(k) => Text::Clip(b1.text.clone() * k),
            None => decoder_text.clone(),
        };
        let cond = Condition {
            identity: &b1.identity,
            encoder_text: &encoder_text,
            decoder_text: &decoder_text,
            guidance: None,
        };
        let out = self.forward_with::<rand_chacha::ChaCha8Rng>(
            frozen,
            batch.speech.clone(),
            &b1.lengths,
            cond,
            Codes::ArgMin,
        );
        let [bsz, t, _] = b1.face.dims();
        let device = b1.face.device();
        let tp = Stage1::padded_len(t);
        let masks = Masks::new(&b1.lengths, tp, &device);
        let zero = Tensor::<1>::zeros([1], &device);
        let top = match (&out.z_top, targets.0) {
            (Some(z2), Some(z1)) => {
                masked_mse(z2.clone(), z1.detach(), &masks.top().valid_time_major())
            }
            _ => zero,
        };
        let bottom = masked_mse(
            out.z_bottom.clone(),
            targets.1.detach(),
            &masks.bottom().valid_time_major(),
        );
        let valid = masks
            .frames()
            .valid_time_major()
            .slice([0..bsz, 0..t, 0..1]);
        // The lip term with the frozen stage 1's metric (`weights.lip` > 0 needs one: checked
        // when training starts).
        let lip = (self.weights.lip > 0.0)
            .then(|| frozen.lip_loss(out.face.clone(), b1.face.clone(), &valid))
            .flatten();
        let (expression, jaw) = face_losses(out.face.clone(), b1.face.clone(), &valid);
        (
            Losses::weighted(top, bottom, expression, jaw, lip, &self.weights),
            out,
        )
    }
}
