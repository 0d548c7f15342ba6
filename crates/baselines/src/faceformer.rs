//! FaceFormer (Fan et al., CVPR 2022) as BASELINES.md §1 describes it: speech features →
//! `audio_feature_map`, a one-layer post-LN transformer decoder whose self-attention carries
//! the periodic ALiBi bias and whose cross-attention sees only the aligned audio, the style
//! embedding `obj_vector` of the subject one-hot, and an autoregressive loop over motion
//! frames (`vertice_map` in, `vertice_map_r` out, the latter initialised to zero). Module
//! names mirror the reference checkpoint's.
//!
//! Motion here is any per-frame vector (`motion_dim`): the 103 FLAME parameters of
//! BASELINES.md §0.7 rule 2 (template 0), or flattened vertex offsets (rule 1).

use burn::module::Module;
use burn::nn::{
    Dropout, DropoutConfig, Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig,
};
use burn::tensor::activation::{relu, softmax};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::{check, periodic};

/// The model's sizes (BASELINES.md §1.2; 3DMEAD benchmark: d = 64, period 25, 4 heads).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaceFormerConfig {
    /// Width of a speech feature frame.
    pub speech_dim: usize,
    /// Audio features per face frame: 2 for 50 Hz features at 25 fps (the reference's
    /// wav2vec 2.0), 1 for features at the frame rate (the run's Whisper / log-mel).
    pub audio_ratio: usize,
    /// Training subjects (the one-hot's length).
    pub n_ids: usize,
    /// Width of a motion frame (103 FLAME parameters, or 3·V vertex coordinates).
    pub motion_dim: usize,
    pub feature_dim: usize,
    pub heads: usize,
    pub period: usize,
    pub dropout: f64,
    /// Train with the incremental loop ([`FaceFormer::forward_incremental`], O(frames)) instead
    /// of the reference's recomputation of the whole prefix at every step (O(frames²)). The
    /// same function without dropout; with dropout, a token's input and keys keep the masks
    /// drawn at its own step instead of fresh ones at every later step.
    #[serde(default)]
    pub incremental_training: bool,
}

impl FaceFormerConfig {
    /// The 3DMEAD benchmark sizes for the given inputs.
    pub fn new(speech_dim: usize, audio_ratio: usize, n_ids: usize, motion_dim: usize) -> Self {
        Self {
            speech_dim,
            audio_ratio,
            n_ids,
            motion_dim,
            feature_dim: 64,
            heads: 4,
            period: 25,
            dropout: 0.1,
            incremental_training: false,
        }
    }

    pub fn validate(&self) -> Result<(), String> {
        check::positive(&[("motion_dim", self.motion_dim)])?;
        let (d, h, p) = (self.feature_dim, self.heads, self.dropout);
        check_decoder(d, h, self.speech_dim, self.audio_ratio, self.period, p)
    }

    pub fn init(&self, device: &Device) -> FaceFormer {
        let d = self.feature_dim;
        FaceFormer {
            audio_feature_map: LinearConfig::new(self.speech_dim, d).init(device),
            vertice_map: LinearConfig::new(self.motion_dim, d).init(device),
            // Zero weights and bias: the first predictions are the template (BASELINES §1.2).
            vertice_map_r: LinearConfig::new(d, self.motion_dim)
                .with_initializer(Initializer::Zeros)
                .init(device),
            obj_vector: LinearConfig::new(self.n_ids.max(1), d)
                .with_bias(false)
                .init(device),
            transformer_decoder: DecoderLayer::new(d, self.heads, self.dropout, device),
            ppe_dropout: DropoutConfig::new(self.dropout).init(),
            heads: self.heads,
            period: self.period,
            audio_ratio: self.audio_ratio,
        }
    }
}

/// Multi-head attention as PyTorch's `nn.MultiheadAttention` computes it (biased input and
/// output projections, logits scaled by the head width), with an additive float bias
/// `(heads, Tq, Tk)` instead of a boolean mask so the periodic ALiBi terms fit.
#[derive(Module, Debug)]
pub struct Attention {
    pub q: Linear,
    pub k: Linear,
    pub v: Linear,
    pub out_proj: Linear,
    pub dropout: Dropout,
    pub heads: usize,
}

impl Attention {
    fn new(d: usize, heads: usize, dropout: f64, device: &Device) -> Self {
        Self {
            q: LinearConfig::new(d, d).init(device),
            k: LinearConfig::new(d, d).init(device),
            v: LinearConfig::new(d, d).init(device),
            out_proj: LinearConfig::new(d, d).init(device),
            dropout: DropoutConfig::new(dropout).init(),
            heads,
        }
    }

    /// `(B, Tq, d)` queries over `(B, Tk, d)` keys/values with `bias (heads, Tq, Tk)` →
    /// `(B, Tq, d)`.
    pub fn forward(&self, query: Tensor<3>, memory: Tensor<3>, bias: Tensor<3>) -> Tensor<3> {
        let [b, tq, d] = query.dims();
        let tk = memory.dims()[1];
        let (h, dh) = (self.heads, d / self.heads);
        let split = |x: Tensor<3>, t: usize| x.reshape([b, t, h, dh]).swap_dims(1, 2);
        let q = split(self.q.forward(query), tq);
        let k = split(self.k.forward(memory.clone()), tk);
        let v = split(self.v.forward(memory), tk);
        let logits = q.matmul(k.swap_dims(2, 3)) / (dh as f64).sqrt() + bias.unsqueeze::<4>();
        let w = self.dropout.forward(softmax(logits, 3));
        let ctx = w.matmul(v).swap_dims(1, 2).reshape([b, tq, d]);
        self.out_proj.forward(ctx)
    }
}

/// One post-LN decoder layer as PyTorch's `nn.TransformerDecoderLayer` (ReLU feed-forward
/// of width 2d, dropout on every residual branch).
#[derive(Module, Debug)]
pub struct DecoderLayer {
    pub self_attn: Attention,
    pub multihead_attn: Attention,
    pub linear1: Linear,
    pub linear2: Linear,
    pub norm1: LayerNorm,
    pub norm2: LayerNorm,
    pub norm3: LayerNorm,
    pub dropout: Dropout,
}

impl DecoderLayer {
    pub(crate) fn new(d: usize, heads: usize, dropout: f64, device: &Device) -> Self {
        Self {
            self_attn: Attention::new(d, heads, dropout, device),
            multihead_attn: Attention::new(d, heads, dropout, device),
            linear1: LinearConfig::new(d, 2 * d).init(device),
            linear2: LinearConfig::new(2 * d, d).init(device),
            norm1: LayerNormConfig::new(d).init(device),
            norm2: LayerNormConfig::new(d).init(device),
            norm3: LayerNormConfig::new(d).init(device),
            dropout: DropoutConfig::new(dropout).init(),
        }
    }

    /// `x (B, T, d)` over `memory (B, S, d)` → `(B, T, d)`.
    pub(crate) fn forward(
        &self,
        x: Tensor<3>,
        memory: Tensor<3>,
        self_bias: Tensor<3>,
        memory_bias: Tensor<3>,
    ) -> Tensor<3> {
        let sa = self.self_attn.forward(x.clone(), x.clone(), self_bias);
        let x = self.norm1.forward(x + self.dropout.forward(sa));
        self.after_self_attention(x, memory, memory_bias)
    }

    /// The rest of the layer after `x = norm1(x + SA(x))`.
    fn after_self_attention(
        &self,
        x: Tensor<3>,
        memory: Tensor<3>,
        memory_bias: Tensor<3>,
    ) -> Tensor<3> {
        let ca = self.multihead_attn.forward(x.clone(), memory, memory_bias);
        let x = self.norm2.forward(x + self.dropout.forward(ca));
        let ff = self
            .linear2
            .forward(self.dropout.forward(relu(self.linear1.forward(x.clone()))));
        self.norm3.forward(x + self.dropout.forward(ff))
    }
}

/// The checks of a FaceFormer-like decoder's sizes (FaceFormer's and CodeTalker's stage 2).
pub(crate) fn check_decoder(
    feature_dim: usize,
    heads: usize,
    speech_dim: usize,
    audio_ratio: usize,
    period: usize,
    dropout: f64,
) -> Result<(), String> {
    check::heads("feature_dim", feature_dim, heads)?;
    let sizes = [
        ("speech_dim", speech_dim),
        ("audio_ratio", audio_ratio),
        ("period", period),
    ];
    check::positive(&sizes)?;
    check::dropout("dropout", dropout)
}

#[derive(Module, Debug)]
pub struct FaceFormer {
    pub audio_feature_map: Linear,
    pub vertice_map: Linear,
    pub vertice_map_r: Linear,
    pub obj_vector: Linear,
    pub transformer_decoder: DecoderLayer,
    pub ppe_dropout: Dropout,
    pub heads: usize,
    pub period: usize,
    pub audio_ratio: usize,
}

/// The periodic self-attention bias `(heads, T, T)` and the audio alignment mask
/// `(heads, T, S)` of a decoder over `t` tokens and `s` audio frames.
pub(crate) fn decoder_biases(
    heads: usize,
    period: usize,
    audio_ratio: usize,
    t: usize,
    s: usize,
    device: &Device,
) -> (Tensor<3>, Tensor<3>) {
    let self_bias = periodic::periodic_bias(heads, t, period);
    let mask = periodic::alignment_mask(t, s, audio_ratio);
    (
        tensor3(self_bias, [heads, t, t], device),
        tensor3(mask, [1, t, s], device).repeat_dim(0, heads),
    )
}

pub(crate) fn tensor3(values: Vec<f32>, shape: [usize; 3], device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(values, shape), device)
}

impl FaceFormer {
    fn d(&self) -> usize {
        self.obj_vector.weight.dims()[1]
    }

    /// Speech `(1, S, speech_dim)` → audio memory `(1, S, d)`.
    pub fn audio(&self, speech: Tensor<3>) -> Tensor<3> {
        self.audio_feature_map.forward(speech)
    }

    /// One-hot `(1, n_ids)` → style `(1, 1, d)`.
    pub fn style(&self, identity: Tensor<2>) -> Tensor<3> {
        self.obj_vector.forward(identity).unsqueeze_dim(1)
    }

    fn ppe(&self, tokens: Tensor<3>) -> Tensor<3> {
        let [_, t, d] = tokens.dims();
        let pe = tensor3(
            periodic::ppe(t, d, self.period),
            [1, t, d],
            &tokens.device(),
        );
        self.ppe_dropout.forward(tokens + pe)
    }

    /// One decoder pass over all `tokens (B, T, d)` → motion `(B, T, motion_dim)`.
    fn pass(&self, tokens: Tensor<3>, audio: Tensor<3>) -> Tensor<3> {
        self.vertice_map_r.forward(self.pass_hidden(tokens, audio))
    }

    /// The decoder's output `(B, T, d)` before `vertice_map_r`.
    fn pass_hidden(&self, tokens: Tensor<3>, audio: Tensor<3>) -> Tensor<3> {
        let (t, s) = (tokens.dims()[1], audio.dims()[1]);
        let (self_bias, memory_bias) = decoder_biases(
            self.heads,
            self.period,
            self.audio_ratio,
            t,
            s,
            &tokens.device(),
        );
        self.transformer_decoder
            .forward(self.ppe(tokens), audio, self_bias, memory_bias)
    }

    /// `vertice_map ∘ vertice_map_r` as one affine map `d → d` (weight `(d, d)`, bias
    /// `(1, 1, d)`): the loop feeds each output frame back through both, and composing them
    /// first is the same function without the `motion_dim`-wide intermediate at every step
    /// (~140× less work per step for a 14,529-coordinate head). The outputs themselves go
    /// through `vertice_map_r` once, for all frames.
    fn feedback_map(&self) -> (Tensor<2>, Tensor<3>) {
        let (wr, wm) = (
            self.vertice_map_r.weight.val(),
            self.vertice_map.weight.val(),
        );
        let w = wr.matmul(wm.clone());
        let br = self
            .vertice_map_r
            .bias
            .as_ref()
            .map(|b| b.val().unsqueeze::<2>().matmul(wm))
            .unwrap_or_else(|| Tensor::zeros([1, w.dims()[1]], &w.device()));
        let b = match &self.vertice_map.bias {
            Some(bm) => br + bm.val().unsqueeze::<2>(),
            None => br,
        };
        (w, b.unsqueeze::<3>())
    }

    fn feedback(map: &(Tensor<2>, Tensor<3>), x: Tensor<3>) -> Tensor<3> {
        x.matmul(map.0.clone().unsqueeze::<3>()) + map.1.clone()
    }

    /// The reference's autoregressive loop, used for training (BASELINES §1.4: not teacher-
    /// forced; the gradient flows through the whole chain): token 0 is the style alone; at
    /// step i the decoder runs over the whole prefix and its last output, mapped back by
    /// `vertice_map` plus the style, becomes token i+1. Returns the last pass's `frames`
    /// outputs `(1, frames, motion_dim)`. O(frames²) decoder work, as in the reference.
    pub fn forward_autoregressive(
        &self,
        speech: Tensor<3>,
        identity: Tensor<2>,
        frames: usize,
    ) -> Tensor<3> {
        let audio = self.audio(speech);
        let style = self.style(identity);
        let map = self.feedback_map();
        let mut tokens = style.clone();
        let mut hidden = None;
        for i in 0..frames {
            let h = self.pass_hidden(tokens.clone(), audio.clone());
            if i + 1 < frames {
                let last = h.clone().narrow(1, i, 1);
                tokens = Tensor::cat(vec![tokens, Self::feedback(&map, last) + style.clone()], 1);
            }
            hidden = Some(h);
        }
        match hidden {
            Some(h) => self.vertice_map_r.forward(h),
            None => Tensor::zeros(
                [style.dims()[0], 0, self.vertice_map.weight.dims()[0]],
                &style.device(),
            ),
        }
    }

    /// Teacher forcing (the reference's validation): inputs are the ground truth shifted by
    /// one frame, frame 0 the template's offset (zeros) — through `vertice_map`, so token 0
    /// carries its bias, unlike the autoregressive token 0 (BASELINES §1.6, kept as is).
    /// `target (1, T, motion_dim)` → `(1, T, motion_dim)`.
    pub fn forward_teacher_forced(
        &self,
        speech: Tensor<3>,
        identity: Tensor<2>,
        target: Tensor<3>,
    ) -> Tensor<3> {
        let [_, t, m] = target.dims();
        let audio = self.audio(speech);
        let style = self.style(identity);
        let shifted = Tensor::cat(
            vec![
                Tensor::zeros([1, 1, m], &target.device()),
                target.narrow(1, 0, t.saturating_sub(1)),
            ],
            1,
        );
        let tokens = self.vertice_map.forward(shifted) + style;
        self.pass(tokens, audio)
    }

    /// The autoregressive loop with a key/value cache (BASELINES §1.6): token i's self-
    /// attention keys and values do not change once computed (one causal layer; PPE depends
    /// only on the position), so each step runs the layer for the newest token only — the
    /// reference loop's result (exactly, in evaluation mode) in O(frames) work, for any
    /// length. The audio's cross-attention keys and values are computed once.
    /// `speech (B, S, speech_dim)`, `identity (B, n_ids)` → `(B, frames, motion_dim)`.
    pub fn forward_incremental(
        &self,
        speech: Tensor<3>,
        identity: Tensor<2>,
        frames: usize,
    ) -> Tensor<3> {
        let device = speech.device();
        let b = speech.dims()[0];
        let d = self.d();
        let (h, dh) = (self.heads, d / self.heads);
        let scale = (dh as f64).sqrt();
        let audio = self.audio(speech);
        let s = audio.dims()[1];
        let style = self.style(identity);
        let layer = &self.transformer_decoder;
        let (sa, ca) = (&layer.self_attn, &layer.multihead_attn);
        let heads = |t: Tensor<3>, n: usize| t.reshape([b, n, h, dh]).swap_dims(1, 2);
        let audio_k = heads(ca.k.forward(audio.clone()), s).swap_dims(2, 3);
        let audio_v = heads(ca.v.forward(audio), s);
        let map = self.feedback_map();
        let mut token = style.clone();
        let mut keys: Vec<Tensor<4>> = Vec::with_capacity(frames);
        let mut values: Vec<Tensor<4>> = Vec::with_capacity(frames);
        let mut out = Vec::with_capacity(frames);
        for i in 0..frames {
            // Position i's input: its token plus the PPE of i.
            let pe = periodic::ppe_row(i, d, self.period);
            let x = self
                .ppe_dropout
                .forward(token + tensor3(pe, [1, 1, d], &device));
            keys.push(heads(sa.k.forward(x.clone()), 1));
            values.push(heads(sa.v.forward(x.clone()), 1));
            let q = heads(sa.q.forward(x.clone()), 1);
            let k = Tensor::cat(keys.clone(), 2).swap_dims(2, 3);
            let v = Tensor::cat(values.clone(), 2);
            let bias = tensor3(
                periodic::periodic_bias_row(h, i, self.period),
                [h, 1, i + 1],
                &device,
            );
            let w = sa
                .dropout
                .forward(softmax(q.matmul(k) / scale + bias.unsqueeze::<4>(), 3));
            let ctx = w.matmul(v).swap_dims(1, 2).reshape([b, 1, d]);
            let x = layer
                .norm1
                .forward(x + layer.dropout.forward(sa.out_proj.forward(ctx)));
            // Cross-attention of this frame over the audio, through its alignment row.
            let row = periodic::alignment_row(i, s, self.audio_ratio);
            let q = heads(ca.q.forward(x.clone()), 1);
            let mask = tensor3(row, [1, 1, s], &device).unsqueeze::<4>();
            let w = ca
                .dropout
                .forward(softmax(q.matmul(audio_k.clone()) / scale + mask, 3));
            let ctx = w.matmul(audio_v.clone()).swap_dims(1, 2).reshape([b, 1, d]);
            let x = layer
                .norm2
                .forward(x + layer.dropout.forward(ca.out_proj.forward(ctx)));
            let ff = layer.linear2.forward(
                layer
                    .dropout
                    .forward(relu(layer.linear1.forward(x.clone()))),
            );
            let x = layer.norm3.forward(x + layer.dropout.forward(ff));
            token = Self::feedback(&map, x.clone()) + style.clone();
            out.push(x);
        }
        if out.is_empty() {
            return Tensor::zeros([b, 0, self.vertice_map.weight.dims()[0]], &device);
        }
        self.vertice_map_r.forward(Tensor::cat(out, 1))
    }

    /// Training's forward: the reference loop, or the incremental one when the config asks.
    pub fn forward_train(
        &self,
        speech: Tensor<3>,
        identity: Tensor<2>,
        frames: usize,
        incremental: bool,
    ) -> Tensor<3> {
        if incremental {
            self.forward_incremental(speech, identity, frames)
        } else {
            self.forward_autoregressive(speech, identity, frames)
        }
    }

    /// Inference: the incremental loop in evaluation mode (call on `.valid()` or a
    /// non-autodiff module: dropout is then off). `speech (1, S, speech_dim)` →
    /// `(frames, motion_dim)` row-major on the host. Deterministic.
    pub fn generate(&self, speech: Tensor<3>, identity: Tensor<2>, frames: usize) -> Vec<f32> {
        vqvae2::host(self.forward_incremental(speech, identity, frames))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_composed_feedback_is_vertice_map_after_vertice_map_r() {
        let device = Device::flex();
        device.seed(3);
        let c = FaceFormerConfig {
            feature_dim: 16,
            ..FaceFormerConfig::new(4, 1, 2, 300)
        };
        let mut m = c.init(&device);
        m.vertice_map_r = LinearConfig::new(16, 300).init(&device);
        let x = Tensor::<3>::random(
            [2, 5, 16],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &device,
        );
        let two_steps = vqvae2::host(m.vertice_map.forward(m.vertice_map_r.forward(x.clone())));
        let composed = vqvae2::host(FaceFormer::feedback(&m.feedback_map(), x));
        let scale = two_steps.iter().map(|v| v.abs()).fold(0.0f32, f32::max);
        assert!(scale > 0.1);
        for (a, b) in two_steps.iter().zip(&composed) {
            assert!((a - b).abs() < 1e-5 * scale.max(1.0), "{a} vs {b}");
        }
    }
}
