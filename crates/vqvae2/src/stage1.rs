//! Stage 1: the conditional hierarchical VQ-VAE that learns a discrete prior of face motion
//! (SPEC §3): `Stage1 { encoder, quantizers, decoder }`.

use burn::module::{Module, Param};
use burn::nn::LinearConfig;
use burn::nn::conv::Conv1dConfig;
use burn::tensor::{Device, Int, Tensor};

use crate::blocks::{Masks, Text, UpBlock, pad_time, to_channels};
use crate::config::Stage1Config;
use crate::encoder::{BottomLevel, Decoder, Encoder, TopLevel, down_path};
use crate::losses::{LossWeights, Losses, face_losses};
use crate::quantizer::Quantizer;
use crate::transformer::TransformerConfig;

/// The inputs of one batch. Face frames `(B, T, 103)`, `lengths` valid frames per item
/// (the rest is padding), identity `(B, n_ids)`, text embedding `(B, text_dim)`.
#[derive(Debug, Clone)]
pub struct Batch {
    pub face: Tensor<3>,
    pub lengths: Vec<usize>,
    pub identity: Tensor<2>,
    pub text: Tensor<2>,
}

/// Everything the forward pass produces.
#[derive(Debug, Clone)]
pub struct Stage1Output {
    /// `(B, T, 103)` reconstruction (unpadded length).
    pub recon: Tensor<3>,
    /// Pre-quantisation latents `(B, T/16, d)` and `(B, T/8, d)` (padded lengths);
    /// `z_top` is `None` without the top level.
    pub z_top: Option<Tensor<3>>,
    pub z_bottom: Tensor<3>,
    pub top_codes: Option<Tensor<2, Int>>,
    pub bottom_codes: Tensor<2, Int>,
    /// The latents as each codebook compares them (see [`crate::quantizer::Quantized::z_code`]).
    pub z_top_code: Option<Tensor<3>>,
    pub z_bottom_code: Tensor<3>,
    pub loss: Losses,
}

/// Per-dimension standardisation of face frames (see [`Stage1Config::normalize`]): set from
/// the training set before training, saved with the weights, never trained.
#[derive(Module, Debug)]
pub struct FaceNorm {
    /// `(103,)` mean and scale.
    pub mean: Param<Tensor<1>>,
    pub scale: Param<Tensor<1>>,
}

impl FaceNorm {
    fn new(dim: usize, device: &Device) -> Self {
        Self {
            mean: Param::from_tensor(Tensor::zeros([dim], device)),
            scale: Param::from_tensor(Tensor::ones([dim], device)),
        }
    }

    fn stats(&self) -> (Tensor<3>, Tensor<3>) {
        let d = self.mean.val().dims()[0];
        (
            self.mean.val().detach().reshape([1, 1, d]),
            self.scale.val().detach().reshape([1, 1, d]),
        )
    }

    /// `(B, T, C)` raw → standardised.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let (m, s) = self.stats();
        (x - m) / s
    }

    /// `(B, T, C)` standardised → raw.
    pub fn inverse(&self, y: Tensor<3>) -> Tensor<3> {
        let (m, s) = self.stats();
        y * s + m
    }
}

/// What [`Stage1::encode`] computes.
struct Encoded {
    masks: Masks,
    face: Tensor<3>,
    z_top: Option<Tensor<3>>,
    qt: Option<crate::quantizer::Quantized>,
    z_bottom: Tensor<3>,
}

/// The lip-vertex metric `M (103, 103)` of [`crate::losses::lip_loss`]: set from the training
/// data before training (`Stage1Data::lip_metric`), saved with the weights, never trained.
#[derive(Module, Debug)]
pub struct LipMetric {
    pub metric: Param<Tensor<2>>,
}

/// The two codebooks: `Q_top` (absent without the top level) and `Q_bottom`.
#[derive(Module, Debug)]
pub struct Quantizers {
    pub top: Option<Quantizer>,
    pub bottom: Quantizer,
}

/// The stage-1 model. Field names follow the paper.
#[derive(Module, Debug)]
pub struct Stage1 {
    /// Face standardisation (absent in the reference configuration).
    pub norm: Option<FaceNorm>,
    /// The lip-vertex metric, present when `w_lip > 0` (absent in the reference).
    pub lip: Option<LipMetric>,
    /// Face `(B, T, 103)` → `z_top (B, T/16, d)`, `z_bottom (B, T/8, d)`.
    pub encoder: Encoder,
    pub quantizers: Quantizers,
    /// `Q_top`, `Q_bottom` → face `(B, T, 103)`.
    pub decoder: Decoder,
    /// Commitment weight β.
    pub beta: f64,
    #[module(skip)]
    pub weights: LossWeights,
}

impl Stage1Config {
    pub fn init(&self, device: &Device) -> Stage1 {
        let c = self;
        let d = c.d_model;
        let top = c.variant.uses_top();
        let fusion = || c.fusion(device);
        let quantizer =
            |k: usize| Quantizer::build(k, d, c.code_dim, c.ema_decay.is_some(), device);
        let transformer = |layers: usize| TransformerConfig::of(c, layers, c.n_heads).init(device);
        // Built in the order the parameters have always been drawn in (down path, top level,
        // Q_top, bottom level, Q_bottom, decoder), so a seed gives the same model as before
        // the modules were grouped.
        let norm = c.normalize.then(|| FaceNorm::new(c.face_dim, device));
        let lip = (c.w_lip > 0.0).then(|| LipMetric {
            metric: Param::from_tensor(Tensor::zeros([c.face_dim, c.face_dim], device)),
        });
        let down = down_path(c.face_dim, d, device);
        let top_level = top.then(|| TopLevel::new(d, fusion, || transformer(c.top_layers), device));
        let q_top = top.then(|| quantizer(c.top_codes));
        let bottom = BottomLevel::new(d, top, fusion, || transformer(c.bottom_layers), device);
        let q_bottom = quantizer(c.bottom_codes);
        let mut decoder = Decoder {
            up_top: if top {
                (0..4).map(|_| UpBlock::new(d, d, device)).collect()
            } else {
                Vec::new()
            },
            linear_top: top.then(|| LinearConfig::new(d, d).init(device)),
            up_bottom: (0..3).map(|_| UpBlock::new(d, d, device)).collect(),
            fusion: fusion(),
            transformer: transformer(c.decoder_layers),
            output: Conv1dConfig::new(d, c.face_dim, 3).init(device),
        };
        decoder.set_norm(c.norm);
        let mut encoder = Encoder {
            down,
            top: top_level,
            bottom,
        };
        encoder.set_norm(c.norm);
        Stage1 {
            norm,
            lip,
            encoder,
            quantizers: Quantizers {
                top: q_top,
                bottom: q_bottom,
            },
            decoder,
            beta: c.beta,
            weights: c.loss_weights(),
        }
    }
}

impl Stage1 {
    pub fn has_top(&self) -> bool {
        self.quantizers.top.is_some()
    }

    /// Padded length used inside for `t` frames: the next multiple of 16.
    pub fn padded_len(t: usize) -> usize {
        t.div_ceil(16).max(1) * 16
    }

    /// Standardised face `(B, T_p, 103)` → channels-first encoder input.
    fn encoder_input(&self, face: Tensor<3>) -> Tensor<3> {
        let face = match &self.norm {
            Some(n) => n.forward(face),
            None => face,
        };
        to_channels(face) // (B, 103, T_p)
    }

    /// The decoder's output `(B, T_p, 103)` in the model's face space → raw face units.
    pub fn denormalize(&self, y: Tensor<3>) -> Tensor<3> {
        match &self.norm {
            Some(n) => n.inverse(y),
            None => y,
        }
    }

    /// Sets the face standardisation from training statistics (per-dimension mean and
    /// standard deviation; the scale is floored at [`crate::config::SCALE_FLOOR`]). No-op
    /// without [`Stage1Config::normalize`].
    pub fn set_face_stats(&mut self, mean: &[f32], std: &[f32]) {
        let Some(norm) = self.norm.as_mut() else {
            return;
        };
        let put = |p: &Param<Tensor<1>>, v: Vec<f32>| {
            let n = v.len();
            crate::quantizer::put(p, v, [n])
        };
        let scale: Vec<f32> = std
            .iter()
            .map(|s| s.max(crate::config::SCALE_FLOOR))
            .collect();
        norm.mean = put(&norm.mean, mean.to_vec());
        norm.scale = put(&norm.scale, scale);
    }

    /// Sets the lip-vertex metric (`(103, 103)` row-major, `flame::lip_metric::vertex_metric`).
    /// No-op without the lip term (`w_lip = 0`).
    pub fn set_lip_metric(&mut self, metric: &[f32]) {
        let Some(lip) = self.lip.as_mut() else {
            return;
        };
        let [a, b] = lip.metric.val().dims();
        lip.metric = crate::quantizer::put(&lip.metric, metric.to_vec(), [a, b]);
    }

    /// `L_lip` of a prediction against the truth ([`crate::losses::lip_loss`]), when this model
    /// has the lip metric.
    pub fn lip_loss(
        &self,
        pred: Tensor<3>,
        target: Tensor<3>,
        valid: &Tensor<3>,
    ) -> Option<Tensor<1>> {
        let lip = self.lip.as_ref()?;
        Some(crate::losses::lip_loss(
            lip.metric.val().detach(),
            pred,
            target,
            valid,
        ))
    }

    /// The encoder and both quantisers with arg-min codes: padded face, masks, `z_top`,
    /// `Q_top` (with its loss and codes), `z_bottom`, `Q_bottom`.
    fn encode(&self, batch: &Batch) -> Encoded {
        let [_, t, _] = batch.face.dims();
        let device = batch.face.device();
        let tp = Self::padded_len(t);
        let lengths: Vec<usize> = batch.lengths.iter().map(|&l| l.min(t)).collect();
        let masks = Masks::new(&lengths, tp, &device);
        let face = pad_time(batch.face.clone(), tp);
        let x = self.encoder_input(face.clone());
        let text = Text::Clip(batch.text.clone());
        let (f_bottom, z_top) = self.encoder.top(x, &masks, &batch.identity, &text);
        let qt = match (&z_top, &self.quantizers.top) {
            (Some(z), Some(q)) => {
                Some(q.forward(z.clone(), &masks.top().valid_time_major(), self.beta))
            }
            _ => None,
        };
        let z_bottom = self.encoder.bottom(
            f_bottom,
            qt.as_ref().map(|q| &q.q),
            &masks,
            &batch.identity,
            &text,
        );
        Encoded {
            masks,
            face,
            z_top,
            qt,
            z_bottom,
        }
    }

    /// Pre-quantisation latents of the encoder, `(z_top (B, T/16, d), z_bottom (B, T/8, d))`
    /// at padded lengths: the alignment targets of stage 2.
    pub fn latents(&self, batch: &Batch) -> (Option<Tensor<3>>, Tensor<3>) {
        let e = self.encode(batch);
        (e.z_top, e.z_bottom)
    }

    /// The decoder on given codes: `top (B, T/16)` (ignored without the top level) and
    /// `bottom (B, T/8)` at `batch`'s padded lengths → `(B, T, 103)`. With the arg-min codes of
    /// [`Stage1::forward`] this is its reconstruction; with others it shows what a level carries
    /// (one code everywhere: what is left without it).
    pub fn decode_codes(
        &self,
        batch: &Batch,
        top: Option<Tensor<2, Int>>,
        bottom: Tensor<2, Int>,
    ) -> Tensor<3> {
        crate::in_pool(|| {
            let [b, t, _] = batch.face.dims();
            let device = batch.face.device();
            let lengths: Vec<usize> = batch.lengths.iter().map(|&l| l.min(t)).collect();
            let masks = Masks::new(&lengths, Self::padded_len(t), &device);
            let look = |q: &Quantizer, codes: Tensor<2, Int>| {
                let [n, k] = codes.dims();
                let v = q.lookup(codes.reshape([n * k]));
                let d = v.dims()[1];
                v.reshape([n, k, d])
            };
            let q_top = match (&self.quantizers.top, top) {
                (Some(q), Some(c)) => Some(look(q, c)),
                _ => None,
            };
            let q_bottom = look(&self.quantizers.bottom, bottom);
            let text = Text::Clip(batch.text.clone());
            let y =
                (self.decoder).forward(q_top.as_ref(), &q_bottom, &masks, &batch.identity, &text);
            let recon = self.denormalize(y);
            let fd = recon.dims()[2];
            recon.slice([0..b, 0..t, 0..fd])
        })
    }

    /// Full pass with arg-min codes and the stage-1 loss (on rayon's pool: [`crate::in_pool`]).
    pub fn forward(&self, batch: &Batch) -> Stage1Output {
        crate::in_pool(|| self.forward_here(batch))
    }

    fn forward_here(&self, batch: &Batch) -> Stage1Output {
        let [b, t, _] = batch.face.dims();
        let device = batch.face.device();
        let Encoded {
            masks,
            face,
            z_top,
            qt,
            z_bottom,
        } = self.encode(batch);
        let q_top = qt.as_ref().map(|q| q.q.clone());
        let qb = self.quantizers.bottom.forward(
            z_bottom.clone(),
            &masks.bottom().valid_time_major(),
            self.beta,
        );
        let text = Text::Clip(batch.text.clone());
        let y = (self.decoder).forward(q_top.as_ref(), &qb.q, &masks, &batch.identity, &text);
        let recon_p = self.denormalize(y);

        let valid = masks.frames().valid_time_major();
        let lip = self.lip_loss(recon_p.clone(), face.clone(), &valid);
        let (expression, jaw) = face_losses(recon_p.clone(), face, &valid);
        let top_loss = qt
            .as_ref()
            .map(|q| q.loss.clone())
            .unwrap_or_else(|| Tensor::<1>::zeros([1], &device));
        let fd = recon_p.dims()[2];
        Stage1Output {
            recon: recon_p.slice([0..b, 0..t, 0..fd]),
            z_top,
            z_bottom,
            z_top_code: qt.as_ref().map(|q| q.z_code.clone()),
            top_codes: qt.map(|q| q.indices),
            bottom_codes: qb.indices,
            z_bottom_code: qb.z_code,
            loss: Losses::weighted(top_loss, qb.loss, expression, jaw, lip, &self.weights),
        }
    }
}
