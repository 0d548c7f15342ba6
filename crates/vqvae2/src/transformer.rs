//! `Transformer`: the post-LN transformer encoder stack of SPEC §3 with sinusoidal positions
//! and a key-padding mask, used by every level of both stages.

use burn::module::Module;
use burn::nn::activation::ActivationConfig;
use burn::nn::transformer::{
    TransformerEncoder, TransformerEncoderConfig, TransformerEncoderInput,
};
use burn::tensor::{Device, Tensor, TensorData};

use crate::blocks::{Mask, sinusoids};
use crate::config::Stage1Config;

/// The sizes of one [`Transformer`] stack: `layers` post-LN layers of width `d_model`
/// (feed-forward `d_ff`, ReLU, dropout `dropout`) with `n_heads` heads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TransformerConfig {
    pub d_model: usize,
    pub d_ff: usize,
    pub n_heads: usize,
    pub layers: usize,
    pub dropout: f64,
    /// Train through [`crate::fused`] (`Stage1Config::fused_attention`).
    pub fused_attention: bool,
}

impl TransformerConfig {
    /// Stage 1's width, feed-forward size, dropout and attention kernel with `layers` layers
    /// of `n_heads` heads (stage 2 shares stage 1's width but has its own head count).
    pub fn of(c: &Stage1Config, layers: usize, n_heads: usize) -> Self {
        Self {
            d_model: c.d_model,
            d_ff: c.d_ff,
            n_heads,
            layers,
            dropout: c.dropout,
            fused_attention: c.fused_attention,
        }
    }

    /// The stack (at least one layer).
    pub fn init(&self, device: &Device) -> Transformer {
        Transformer {
            encoder: TransformerEncoderConfig::new(
                self.d_model,
                self.d_ff,
                self.n_heads,
                self.layers.max(1),
            )
            .with_dropout(self.dropout)
            .with_norm_first(false)
            .with_activation(ActivationConfig::Relu)
            .init(device),
            fused: self.fused_attention,
        }
    }
}

/// A transformer stack with sinusoidal positions and a key-padding mask.
#[derive(Module, Debug)]
pub struct Transformer {
    pub encoder: TransformerEncoder,
    /// Train through [`crate::fused`] (`Stage1Config::fused_attention`).
    pub fused: bool,
}

impl Transformer {
    /// (B, T, d) → (B, T, d). On flex the attention is the fused host kernel
    /// ([`crate::fused`]: forward and backward, dropout inside); elsewhere burn's layer. The
    /// result equals burn's layer to float rounding (and, with dropout, in distribution).
    pub fn forward(&self, x: Tensor<3>, mask: &Mask) -> Tensor<3> {
        let [_, t, d] = x.dims();
        let x = x + sinusoids(t, d, &mask.valid.device()).unsqueeze::<3>();
        if !x.is_autodiff() {
            return self.forward_inference(x, &mask.lengths);
        }
        match self
            .fused
            .then(|| self.forward_fused(x.clone(), &mask.lengths))
        {
            Some(Some(y)) => y,
            _ => self
                .encoder
                .forward(TransformerEncoderInput::new(x).mask_pad(mask.pad.clone())),
        }
    }

    /// Training: burn's post-LN layer step by step (`x = norm_1(x + drop(MHA(x)));
    /// x = norm_2(x + drop(FFN(x)))`, the attention weights dropped inside MHA) with the fused
    /// attention. `None` off flex.
    fn forward_fused(&self, mut x: Tensor<3>, lengths: &[usize]) -> Option<Tensor<3>> {
        for layer in &self.encoder.layers {
            let mha = &layer.mha;
            let p = if mha.dropout.training.is_enabled() {
                mha.dropout.prob
            } else {
                0.0
            };
            let q = mha.query.forward(x.clone());
            let k = mha.key.forward(x.clone());
            let v = mha.value.forward(x.clone());
            let drop = crate::fused::training_dropout(p, &q);
            let ctx = crate::fused::self_attention(&q, &k, &v, mha.n_heads, lengths, drop)?;
            let r = layer.dropout.forward(mha.output.forward(ctx));
            x = layer.norm_1.forward(x + r);
            let r = layer.dropout.forward(layer.pwff.forward(x.clone()));
            x = layer.norm_2.forward(x + r);
        }
        Some(x)
    }

    /// burn's differentiable path, always (for tests and training).
    pub fn forward_reference(&self, x: Tensor<3>, mask: &Mask) -> Tensor<3> {
        let [_, t, d] = x.dims();
        let x = x + sinusoids(t, d, &mask.valid.device()).unsqueeze::<3>();
        self.encoder
            .forward(TransformerEncoderInput::new(x).mask_pad(mask.pad.clone()))
    }

    /// Post-LN encoder layers as burn computes them without dropout:
    /// `x = norm_1(x + MHA(x)); x = norm_2(x + FFN(x))`: on flex the whole stack on the host
    /// ([`crate::inference`]), elsewhere burn's layers around the host attention.
    fn forward_inference(&self, x: Tensor<3>, lengths: &[usize]) -> Tensor<3> {
        if let Some(y) = crate::inference::post_ln_stack(&self.encoder, x.clone(), lengths) {
            return y;
        }
        self.forward_layers(x, lengths)
    }

    /// [`Self::forward_inference`] through burn's layers and the host attention (off flex).
    fn forward_layers(&self, mut x: Tensor<3>, lengths: &[usize]) -> Tensor<3> {
        let [b, t, d] = x.dims();
        let device = x.device();
        for layer in &self.encoder.layers {
            let mha = &layer.mha;
            let q = crate::host(mha.query.forward(x.clone()));
            let k = crate::host(mha.key.forward(x.clone()));
            let v = crate::host(mha.value.forward(x.clone()));
            let ctx =
                crate::attention::attention(&q, &k, &v, [b, t, mha.n_heads, mha.d_k], lengths);
            let ctx = Tensor::<3>::from_data(TensorData::new(ctx, [b, t, d]), &device);
            x = layer.norm_1.forward(x + mha.output.forward(ctx));
            x = layer.norm_2.forward(x.clone() + layer.pwff.forward(x));
        }
        x
    }
}
