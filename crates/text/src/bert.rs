//! A BERT-family sentence encoder (all-MiniLM-L6-v2 by default): embeddings, post-LN
//! Transformer layers with exact GELU, mean pooling over the attention mask, L2 normalisation.
//! Module names mirror Hugging Face's `BertModel` checkpoint (`attention.self` is
//! `attention.self_attn` here, `self` being a keyword; the loader remaps it).

#![allow(non_snake_case)]

use burn::module::Module;
use burn::nn::{Embedding, EmbeddingConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::Device;
use burn::tensor::activation::{gelu, softmax};
use burn::tensor::{Bool, Int, Tensor};
use serde::Deserialize;

/// A Hugging Face BERT `config.json`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct BertConfig {
    pub vocab_size: usize,
    pub hidden_size: usize,
    pub num_hidden_layers: usize,
    pub num_attention_heads: usize,
    pub intermediate_size: usize,
    pub max_position_embeddings: usize,
    #[serde(default = "two")]
    pub type_vocab_size: usize,
    #[serde(default = "eps")]
    pub layer_norm_eps: f64,
    #[serde(default = "gelu_name")]
    pub hidden_act: String,
}

fn two() -> usize {
    2
}
fn eps() -> f64 {
    1e-12
}
fn gelu_name() -> String {
    "gelu".into()
}

#[derive(Module, Debug)]
pub struct BertModel {
    pub embeddings: BertEmbeddings,
    pub encoder: BertEncoder,
}

#[derive(Module, Debug)]
pub struct BertEmbeddings {
    pub word_embeddings: Embedding,
    pub position_embeddings: Embedding,
    pub token_type_embeddings: Embedding,
    pub LayerNorm: LayerNorm,
}

#[derive(Module, Debug)]
pub struct BertEncoder {
    pub layer: Vec<BertLayer>,
}

#[derive(Module, Debug)]
pub struct BertLayer {
    pub attention: BertAttention,
    pub intermediate: BertIntermediate,
    pub output: BertOutput,
}

#[derive(Module, Debug)]
pub struct BertAttention {
    pub self_attn: BertSelfAttention,
    pub output: BertOutput,
}

#[derive(Module, Debug)]
pub struct BertSelfAttention {
    pub query: Linear,
    pub key: Linear,
    pub value: Linear,
    pub n_heads: usize,
}

#[derive(Module, Debug)]
pub struct BertIntermediate {
    pub dense: Linear,
}

/// `dense → dropout → LayerNorm(x + residual)`.
#[derive(Module, Debug)]
pub struct BertOutput {
    pub dense: Linear,
    pub LayerNorm: LayerNorm,
}

/// Positions `0..t` for each of `b` rows, `(B, T)` (BERT and CLIP alike).
pub(crate) fn position_ids(b: usize, t: usize, device: &Device) -> Tensor<2, Int> {
    Tensor::<1, Int>::arange(0..t as i64, device)
        .reshape([1, t])
        .repeat_dim(0, b)
}

/// A layer norm of width `d` with the checkpoint's epsilon (BERT and CLIP alike).
pub(crate) fn layer_norm(d: usize, eps: f64, device: &Device) -> LayerNorm {
    LayerNormConfig::new(d).with_epsilon(eps).init(device)
}

impl BertConfig {
    pub fn validate(&self) -> Result<(), String> {
        if self.hidden_act != "gelu" {
            return Err(format!("unsupported hidden_act {:?}", self.hidden_act));
        }
        if self.num_attention_heads == 0
            || !self.hidden_size.is_multiple_of(self.num_attention_heads)
        {
            return Err("hidden_size must be a multiple of num_attention_heads".into());
        }
        Ok(())
    }

    pub fn init(&self, device: &Device) -> BertModel {
        let d = self.hidden_size;
        let ln = || layer_norm(d, self.layer_norm_eps, device);
        BertModel {
            embeddings: BertEmbeddings {
                word_embeddings: EmbeddingConfig::new(self.vocab_size, d).init(device),
                position_embeddings: EmbeddingConfig::new(self.max_position_embeddings, d)
                    .init(device),
                token_type_embeddings: EmbeddingConfig::new(self.type_vocab_size, d).init(device),
                LayerNorm: ln(),
            },
            encoder: BertEncoder {
                layer: (0..self.num_hidden_layers)
                    .map(|_| BertLayer {
                        attention: BertAttention {
                            self_attn: BertSelfAttention {
                                query: LinearConfig::new(d, d).init(device),
                                key: LinearConfig::new(d, d).init(device),
                                value: LinearConfig::new(d, d).init(device),
                                n_heads: self.num_attention_heads,
                            },
                            output: BertOutput {
                                dense: LinearConfig::new(d, d).init(device),
                                LayerNorm: ln(),
                            },
                        },
                        intermediate: BertIntermediate {
                            dense: LinearConfig::new(d, self.intermediate_size).init(device),
                        },
                        output: BertOutput {
                            dense: LinearConfig::new(self.intermediate_size, d).init(device),
                            LayerNorm: ln(),
                        },
                    })
                    .collect(),
            },
        }
    }
}

impl BertOutput {
    fn forward(&self, x: Tensor<3>, residual: Tensor<3>) -> Tensor<3> {
        self.LayerNorm.forward(self.dense.forward(x) + residual)
    }
}

impl BertModel {
    /// Token ids `(B, T)` and a validity mask `(B, T)` (true on real tokens) → hidden states `(B, T, d)`.
    pub fn forward(&self, ids: Tensor<2, Int>, valid: Tensor<2, Bool>) -> Tensor<3> {
        let [b, t] = ids.dims();
        let device = ids.device();
        let e = &self.embeddings;
        let pos = position_ids(b, t, &device);
        let types = Tensor::<2, Int>::zeros([b, t], &device);
        let mut x = e.LayerNorm.forward(
            e.word_embeddings.forward(ids)
                + e.position_embeddings.forward(pos)
                + e.token_type_embeddings.forward(types),
        );
        let pad = valid.bool_not().reshape([b, 1, 1, t]);
        for layer in &self.encoder.layer {
            let sa = &layer.attention.self_attn;
            let [_, _, d] = x.dims();
            let (h, dh) = (sa.n_heads, d / sa.n_heads);
            let heads = |y: Tensor<3>| y.reshape([b, t, h, dh]).swap_dims(1, 2);
            let q = heads(sa.query.forward(x.clone()));
            let k = heads(sa.key.forward(x.clone()));
            let v = heads(sa.value.forward(x.clone()));
            let scores = q.matmul(k.swap_dims(2, 3)) / (dh as f64).sqrt();
            let scores = scores.mask_fill(pad.clone().expand([b, h, t, t]), -1e9);
            let a = softmax(scores, 3)
                .matmul(v)
                .swap_dims(1, 2)
                .reshape([b, t, d]);
            let x1 = layer.attention.output.forward(a, x);
            let y = gelu(layer.intermediate.dense.forward(x1.clone()));
            x = layer.output.forward(y, x1);
        }
        x
    }

    /// Mean-pooled, L2-normalised sentence embeddings `(B, d)`.
    pub fn embed(&self, ids: Tensor<2, Int>, valid: Tensor<2, Bool>) -> Tensor<2> {
        let [b, t] = ids.dims();
        let h = self.forward(ids, valid.clone());
        let [_, _, d] = h.dims();
        let m = valid.float().reshape([b, t, 1]);
        let summed = (h * m.clone()).sum_dim(1).reshape([b, d]);
        let count = m.sum_dim(1).reshape([b, 1]).clamp_min(1e-9);
        let mean = summed / count;
        let norm = mean.clone().square().sum_dim(1).sqrt().clamp_min(1e-12);
        mean / norm
    }
}
