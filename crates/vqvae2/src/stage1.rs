//! Stage 1: the conditional hierarchical VQ-VAE that learns a discrete prior of face motion.

use burn::module::{Module, Param};
use burn::nn::activation::ActivationConfig;
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::transformer::{
    TransformerEncoder, TransformerEncoderConfig, TransformerEncoderInput,
};
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Device, Int, Tensor, TensorData};

use crate::blocks::{DownBlock, Fusion, Mask, UpBlock, replicate_pad, sinusoids};
use crate::config::{Stage1Config, flame_dims};
use crate::quantizer::Quantizer;

/// The inputs of one batch. Face frames `(B, T, 103)`, `lengths` valid frames per item
/// (the rest is padding), identity `(B, n_ids)`, text embedding `(B, text_dim)`.
#[derive(Debug, Clone)]
pub struct Batch {
    pub face: Tensor<3>,
    pub lengths: Vec<usize>,
    pub identity: Tensor<2>,
    pub text: Tensor<2>,
}

/// Masks at the four resolutions the model uses.
#[derive(Debug, Clone)]
pub struct Masks {
    /// T, T/2, T/4, T/8, T/16 (padded length a multiple of 16).
    pub levels: Vec<Mask>,
}

impl Masks {
    pub fn new(lengths: &[usize], t_padded: usize, device: &Device) -> Self {
        let mut levels = vec![Mask::new(lengths, t_padded, device)];
        for _ in 0..4 {
            let next = levels.last().expect("level").halve(device);
            levels.push(next);
        }
        Self { levels }
    }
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

/// Loss terms (scalars as `(1,)` tensors) and the weighted total.
#[derive(Debug, Clone)]
pub struct Losses {
    pub total: Tensor<1>,
    pub top: Tensor<1>,
    pub bottom: Tensor<1>,
    pub expression: Tensor<1>,
    pub jaw: Tensor<1>,
}

/// A transformer stack with sinusoidal positions and a key-padding mask.
#[derive(Module, Debug)]
pub struct Stack {
    pub encoder: TransformerEncoder,
}

impl Stack {
    pub fn new(c: &Stage1Config, layers: usize, heads: usize, device: &Device) -> Self {
        Self {
            encoder: TransformerEncoderConfig::new(c.d_model, c.d_ff, heads, layers.max(1))
                .with_dropout(c.dropout)
                .with_norm_first(false)
                .with_activation(ActivationConfig::Relu)
                .init(device),
        }
    }

    /// (B, T, d) → (B, T, d). Without autodiff (inference) the attention runs on the host
    /// ([`crate::attention`]); the result is the same as burn's layer to float rounding.
    pub fn forward(&self, x: Tensor<3>, mask: &Mask) -> Tensor<3> {
        if x.is_autodiff() {
            return self.forward_reference(x, mask);
        }
        let [_, t, d] = x.dims();
        let x = x + sinusoids(t, d, &mask.valid.device()).unsqueeze::<3>();
        self.forward_inference(x, &mask.lengths)
    }

    /// burn's differentiable path, always (for tests and training).
    pub fn forward_reference(&self, x: Tensor<3>, mask: &Mask) -> Tensor<3> {
        let [_, t, d] = x.dims();
        let x = x + sinusoids(t, d, &mask.valid.device()).unsqueeze::<3>();
        self.encoder
            .forward(TransformerEncoderInput::new(x).mask_pad(mask.pad.clone()))
    }

    /// Post-LN encoder layers as burn computes them without dropout:
    /// `x = norm_1(x + MHA(x)); x = norm_2(x + FFN(x))`, with host attention.
    fn forward_inference(&self, mut x: Tensor<3>, lengths: &[usize]) -> Tensor<3> {
        let host = |y: Tensor<3>| -> Vec<f32> {
            y.into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .expect("f32 activations")
        };
        let [b, t, d] = x.dims();
        let device = x.device();
        for layer in &self.encoder.layers {
            let mha = &layer.mha;
            let q = host(mha.query.forward(x.clone()));
            let k = host(mha.key.forward(x.clone()));
            let v = host(mha.value.forward(x.clone()));
            let ctx =
                crate::attention::attention(&q, &k, &v, [b, t, mha.n_heads, mha.d_k], lengths);
            let ctx = Tensor::<3>::from_data(TensorData::new(ctx, [b, t, d]), &device);
            x = layer.norm_1.forward(x + mha.output.forward(ctx));
            x = layer.norm_2.forward(x.clone() + layer.pwff.forward(x));
        }
        x
    }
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

/// The stage-1 model. Field names follow the paper.
#[derive(Module, Debug)]
pub struct Stage1 {
    /// Face standardisation (absent in the reference configuration).
    pub norm: Option<FaceNorm>,
    /// 103 → d → d → d, to T/8.
    pub down_bottom: Vec<DownBlock>,
    /// d → d, to T/16 (absent without the top level).
    pub down_top: Option<DownBlock>,
    pub fusion_top: Option<Fusion>,
    pub transformer_top: Option<Stack>,
    pub quantizer_top: Option<Quantizer>,
    /// `Linear(Up(Q_top))`, T/16 → T/8.
    pub up_top_bottom: Option<UpBlock>,
    pub linear_top_bottom: Option<Linear>,
    pub fusion_bottom: Fusion,
    pub transformer_bottom: Stack,
    pub quantizer_bottom: Quantizer,
    /// `Linear(Up⁴(Q_top))`, T/16 → T.
    pub up_top_decoder: Vec<UpBlock>,
    pub linear_top_decoder: Option<Linear>,
    /// `Up³(Q_bottom)`, T/8 → T.
    pub up_bottom_decoder: Vec<UpBlock>,
    pub fusion_decoder: Fusion,
    pub transformer_decoder: Stack,
    /// `Conv1d(d → 103, k=3, replicate)`.
    pub output: Conv1d,
    pub beta: f64,
    pub weights: [f64; 4],
}

impl Stage1Config {
    pub fn init(&self, device: &Device) -> Stage1 {
        let c = self;
        let d = c.d_model;
        let cond = c.variant.uses_condition();
        let top = c.variant.uses_top();
        let fusion = || {
            if c.fusion_unit_init {
                Fusion::new_unit(c.n_ids, c.text_dim, d, cond, device)
            } else {
                Fusion::new(c.n_ids, c.text_dim, d, cond, device)
            }
        };
        let quantizer =
            |k: usize| Quantizer::build(k, d, c.code_dim, c.ema_decay.is_some(), device);
        Stage1 {
            norm: c.normalize.then(|| FaceNorm::new(c.face_dim, device)),
            down_bottom: vec![
                DownBlock::new(c.face_dim, d, device),
                DownBlock::new(d, d, device),
                DownBlock::new(d, d, device),
            ],
            down_top: top.then(|| DownBlock::new(d, d, device)),
            fusion_top: top.then(fusion),
            transformer_top: top.then(|| Stack::new(c, c.top_layers, c.n_heads, device)),
            quantizer_top: top.then(|| quantizer(c.top_codes)),
            up_top_bottom: top.then(|| UpBlock::new(d, d, device)),
            linear_top_bottom: top.then(|| LinearConfig::new(d, d).init(device)),
            fusion_bottom: fusion(),
            transformer_bottom: Stack::new(c, c.bottom_layers, c.n_heads, device),
            quantizer_bottom: quantizer(c.bottom_codes),
            up_top_decoder: if top {
                (0..4).map(|_| UpBlock::new(d, d, device)).collect()
            } else {
                Vec::new()
            },
            linear_top_decoder: top.then(|| LinearConfig::new(d, d).init(device)),
            up_bottom_decoder: (0..3).map(|_| UpBlock::new(d, d, device)).collect(),
            fusion_decoder: fusion(),
            transformer_decoder: Stack::new(c, c.decoder_layers, c.n_heads, device),
            output: Conv1dConfig::new(d, c.face_dim, 3).init(device),
            beta: c.beta,
            weights: [c.w_top, c.w_bottom, c.w_exp, c.w_jaw],
        }
    }
}

/// Pads `(B, T, C)` along time to `t_padded` with zeros.
pub fn pad_time(x: Tensor<3>, t_padded: usize) -> Tensor<3> {
    let [b, t, c] = x.dims();
    if t == t_padded {
        return x;
    }
    Tensor::cat(
        vec![x.clone(), Tensor::zeros([b, t_padded - t, c], &x.device())],
        1,
    )
}

/// Masked mean squared error of `(B, T, C)` tensors over valid frames `valid (B, T, 1)`:
/// divided by `C × valid count`.
pub fn masked_mse(a: Tensor<3>, b: Tensor<3>, valid: &Tensor<3>) -> Tensor<1> {
    let [_, _, c] = a.dims();
    let count = valid.clone().sum().clamp_min(1.0) * c as f64;
    ((a - b).square() * valid.clone()).sum() / count
}

fn to_channels(x: Tensor<3>) -> Tensor<3> {
    x.swap_dims(1, 2)
}

impl Stage1 {
    pub fn has_top(&self) -> bool {
        self.quantizer_top.is_some()
    }

    /// Padded length used inside for `t` frames: the next multiple of 16.
    pub fn padded_len(t: usize) -> usize {
        t.div_ceil(16).max(1) * 16
    }

    /// Encoder to pre-quantisation `z_top` (if any), then `Q_top`: returns
    /// `(F_bottom (B, d, T/8), z_top, q_top, top_loss, top_codes)`.
    #[allow(clippy::type_complexity)]
    fn encode_top(
        &self,
        face: Tensor<3>,
        masks: &Masks,
        identity: &Tensor<2>,
        text: &Tensor<2>,
    ) -> (
        Tensor<3>,
        Option<(Tensor<3>, Tensor<3>, Tensor<1>, Tensor<2, Int>, Tensor<3>)>,
    ) {
        let face = match &self.norm {
            Some(n) => n.forward(face),
            None => face,
        };
        let mut x = to_channels(face); // (B, 103, T)
        for (i, block) in self.down_bottom.iter().enumerate() {
            x = block.forward(x, &masks.levels[i]);
        }
        let f_bottom = x; // (B, d, T/8)
        let top = match (
            &self.down_top,
            &self.fusion_top,
            &self.transformer_top,
            &self.quantizer_top,
        ) {
            (Some(down), Some(fusion), Some(stack), Some(quant)) => {
                let f_top = to_channels(down.forward(f_bottom.clone(), &masks.levels[3])); // (B, T/16, d)
                let z_top = stack.forward(fusion.forward(f_top, identity, text), &masks.levels[4]);
                let qt = quant.forward(
                    z_top.clone(),
                    &masks.levels[4].valid_time_major(),
                    self.beta,
                );
                Some((z_top, qt.q, qt.loss, qt.indices, qt.z_code))
            }
            _ => None,
        };
        (f_bottom, top)
    }

    /// Bottom path: `F'_bottom = S ⊙ T ⊙ (Linear(Up(Q_top)) + F_bottom)` → transformer → `z_bottom`.
    pub fn bottom_latent(
        &self,
        f_bottom: Tensor<3>,
        q_top: Option<&Tensor<3>>,
        masks: &Masks,
        identity: &Tensor<2>,
        text: &Tensor<2>,
    ) -> Tensor<3> {
        let mut x = to_channels(f_bottom); // (B, T/8, d)
        if let (Some(q), Some(up), Some(lin)) =
            (q_top, &self.up_top_bottom, &self.linear_top_bottom)
        {
            let u = up.forward(to_channels(q.clone()), &masks.levels[4], &masks.levels[3]);
            x = lin.forward(to_channels(u)) + x;
        }
        self.transformer_bottom.forward(
            self.fusion_bottom.forward(x, identity, text),
            &masks.levels[3],
        )
    }

    /// Decoder: `F'_rec = S ⊙ T ⊙ (Linear(Up⁴(Q_top)) + Up³(Q_bottom))` → transformer → conv:
    /// `(B, T/16, d)`, `(B, T/8, d)` → `(B, T_padded, 103)`.
    pub fn decode(
        &self,
        q_top: Option<&Tensor<3>>,
        q_bottom: &Tensor<3>,
        masks: &Masks,
        identity: &Tensor<2>,
        text: &Tensor<2>,
    ) -> Tensor<3> {
        let mut b = to_channels(q_bottom.clone());
        for (i, up) in self.up_bottom_decoder.iter().enumerate() {
            b = up.forward(b, &masks.levels[3 - i], &masks.levels[2 - i]);
        }
        let mut x = to_channels(b); // (B, T, d)
        if let (Some(q), Some(lin)) = (q_top, &self.linear_top_decoder) {
            let mut t = to_channels(q.clone());
            for (i, up) in self.up_top_decoder.iter().enumerate() {
                t = up.forward(t, &masks.levels[4 - i], &masks.levels[3 - i]);
            }
            x = lin.forward(to_channels(t)) + x;
        }
        let h = self.transformer_decoder.forward(
            self.fusion_decoder.forward(x, identity, text),
            &masks.levels[0],
        );
        let h = masks.levels[0].fill_padding(to_channels(h));
        let y = to_channels(self.output.forward(replicate_pad(h)));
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

    /// Pre-quantisation latents of the encoder, `(z_top (B, T/16, d), z_bottom (B, T/8, d))`
    /// at padded lengths: the alignment targets of stage 2.
    pub fn latents(&self, batch: &Batch) -> (Option<Tensor<3>>, Tensor<3>) {
        let [_, t, _] = batch.face.dims();
        let device = batch.face.device();
        let tp = Self::padded_len(t);
        let masks = Masks::new(&batch.lengths, tp, &device);
        let face = pad_time(batch.face.clone(), tp);
        let (f_bottom, top) = self.encode_top(face, &masks, &batch.identity, &batch.text);
        let q_top = top.as_ref().map(|t| t.1.clone());
        let z_bottom = self.bottom_latent(
            f_bottom,
            q_top.as_ref(),
            &masks,
            &batch.identity,
            &batch.text,
        );
        (top.map(|t| t.0), z_bottom)
    }

    /// Full pass with arg-min codes and the stage-1 loss.
    pub fn forward(&self, batch: &Batch) -> Stage1Output {
        let [b, t, _] = batch.face.dims();
        let device = batch.face.device();
        let tp = Self::padded_len(t);
        let lengths: Vec<usize> = batch.lengths.iter().map(|&l| l.min(t)).collect();
        let masks = Masks::new(&lengths, tp, &device);
        let face = pad_time(batch.face.clone(), tp);
        let (f_bottom, top) = self.encode_top(face.clone(), &masks, &batch.identity, &batch.text);
        let q_top = top.as_ref().map(|t| t.1.clone());
        let z_bottom = self.bottom_latent(
            f_bottom,
            q_top.as_ref(),
            &masks,
            &batch.identity,
            &batch.text,
        );
        let qb = self.quantizer_bottom.forward(
            z_bottom.clone(),
            &masks.levels[3].valid_time_major(),
            self.beta,
        );
        let recon_p = self.decode(q_top.as_ref(), &qb.q, &masks, &batch.identity, &batch.text);

        let valid = masks.levels[0].valid_time_major();
        let e = flame_dims::EXPR;
        let fd = recon_p.dims()[2];
        let mse_exp = masked_mse(
            recon_p.clone().slice([0..b, 0..tp, 0..e]),
            face.clone().slice([0..b, 0..tp, 0..e]),
            &valid,
        );
        let mse_jaw = masked_mse(
            recon_p.clone().slice([0..b, 0..tp, e..fd]),
            face.slice([0..b, 0..tp, e..fd]),
            &valid,
        );
        let zero = Tensor::<1>::zeros([1], &device);
        let top_loss = top
            .as_ref()
            .map(|t| t.2.clone())
            .unwrap_or_else(|| zero.clone());
        let [w_top, w_bottom, w_exp, w_jaw] = self.weights;
        let total = top_loss.clone() * w_top
            + qb.loss.clone() * w_bottom
            + mse_exp.clone() * w_exp
            + mse_jaw.clone() * w_jaw;
        Stage1Output {
            recon: recon_p.slice([0..b, 0..t, 0..fd]),
            z_top: top.as_ref().map(|t| t.0.clone()),
            z_bottom,
            z_top_code: top.as_ref().map(|t| t.4.clone()),
            top_codes: top.map(|t| t.3),
            bottom_codes: qb.indices,
            z_bottom_code: qb.z_code,
            loss: Losses {
                total,
                top: top_loss,
                bottom: qb.loss,
                expression: mse_exp,
                jaw: mse_jaw,
            },
        }
    }
}
