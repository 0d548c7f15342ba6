//! The CLIP text tower (ViT-B/32's by default): token and position embeddings, pre-LN
//! Transformer layers with a causal mask and QuickGELU, a final layer norm, pooling at the
//! end-of-text token and the text projection. Module names mirror Hugging Face's
//! `CLIPModel` checkpoint so weights load without renaming.

use burn::module::Module;
use burn::nn::{Embedding, EmbeddingConfig, LayerNorm, Linear, LinearConfig};
use burn::tensor::activation::{sigmoid, softmax};
use burn::tensor::{Bool, Device, Int, Tensor, TensorData};
use serde::Deserialize;

/// `text_config` of a Hugging Face CLIP `config.json`; defaults are ViT-B/32's.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default)]
pub struct ClipTextConfig {
    pub vocab_size: usize,
    pub hidden_size: usize,
    pub intermediate_size: usize,
    pub num_hidden_layers: usize,
    pub num_attention_heads: usize,
    pub max_position_embeddings: usize,
    pub layer_norm_eps: f64,
    pub hidden_act: String,
    /// Output width (the top-level `projection_dim` of a `CLIPModel` config).
    pub projection_dim: usize,
}

impl Default for ClipTextConfig {
    fn default() -> Self {
        Self {
            vocab_size: 49408,
            hidden_size: 512,
            intermediate_size: 2048,
            num_hidden_layers: 12,
            num_attention_heads: 8,
            max_position_embeddings: 77,
            layer_norm_eps: 1e-5,
            hidden_act: "quick_gelu".into(),
            projection_dim: 512,
        }
    }
}

impl ClipTextConfig {
    /// Reads a `CLIPModel` (`text_config` + `projection_dim`) or `CLIPTextModelWithProjection` config.
    pub fn from_json(text: &str) -> Result<Self, String> {
        let v: serde_json::Value = serde_json::from_str(text).map_err(|e| e.to_string())?;
        let mut c: ClipTextConfig = match v.get("text_config") {
            Some(t) => serde_json::from_value(t.clone()).map_err(|e| e.to_string())?,
            None => serde_json::from_value(v.clone()).map_err(|e| e.to_string())?,
        };
        if let Some(p) = v.get("projection_dim").and_then(|p| p.as_u64()) {
            c.projection_dim = p as usize;
        }
        if c.hidden_act != "quick_gelu" && c.hidden_act != "gelu" {
            return Err(format!("unsupported hidden_act {:?}", c.hidden_act));
        }
        if c.num_attention_heads == 0 || !c.hidden_size.is_multiple_of(c.num_attention_heads) {
            return Err("hidden_size must be a multiple of num_attention_heads".into());
        }
        Ok(c)
    }

    pub fn init(&self, device: &Device) -> ClipTextModel {
        let d = self.hidden_size;
        let ln = || crate::bert::layer_norm(d, self.layer_norm_eps, device);
        ClipTextModel {
            text_model: ClipTextTransformer {
                embeddings: ClipEmbeddings {
                    token_embedding: EmbeddingConfig::new(self.vocab_size, d).init(device),
                    position_embedding: EmbeddingConfig::new(self.max_position_embeddings, d)
                        .init(device),
                },
                encoder: ClipEncoder {
                    layers: (0..self.num_hidden_layers)
                        .map(|_| ClipLayer {
                            self_attn: ClipAttention {
                                q_proj: LinearConfig::new(d, d).init(device),
                                k_proj: LinearConfig::new(d, d).init(device),
                                v_proj: LinearConfig::new(d, d).init(device),
                                out_proj: LinearConfig::new(d, d).init(device),
                                n_heads: self.num_attention_heads,
                            },
                            layer_norm1: ln(),
                            mlp: ClipMlp {
                                fc1: LinearConfig::new(d, self.intermediate_size).init(device),
                                fc2: LinearConfig::new(self.intermediate_size, d).init(device),
                                quick_gelu: self.hidden_act == "quick_gelu",
                            },
                            layer_norm2: ln(),
                        })
                        .collect(),
                },
                final_layer_norm: ln(),
            },
            text_projection: LinearConfig::new(d, self.projection_dim)
                .with_bias(false)
                .init(device),
        }
    }
}

#[derive(Module, Debug)]
pub struct ClipTextModel {
    pub text_model: ClipTextTransformer,
    pub text_projection: Linear,
}

#[derive(Module, Debug)]
pub struct ClipTextTransformer {
    pub embeddings: ClipEmbeddings,
    pub encoder: ClipEncoder,
    pub final_layer_norm: LayerNorm,
}

#[derive(Module, Debug)]
pub struct ClipEmbeddings {
    pub token_embedding: Embedding,
    pub position_embedding: Embedding,
}

#[derive(Module, Debug)]
pub struct ClipEncoder {
    pub layers: Vec<ClipLayer>,
}

#[derive(Module, Debug)]
pub struct ClipLayer {
    pub self_attn: ClipAttention,
    pub layer_norm1: LayerNorm,
    pub mlp: ClipMlp,
    pub layer_norm2: LayerNorm,
}

#[derive(Module, Debug)]
pub struct ClipAttention {
    pub q_proj: Linear,
    pub k_proj: Linear,
    pub v_proj: Linear,
    pub out_proj: Linear,
    pub n_heads: usize,
}

#[derive(Module, Debug)]
pub struct ClipMlp {
    pub fc1: Linear,
    pub fc2: Linear,
    pub quick_gelu: bool,
}

impl ClipAttention {
    /// (B, T, d) with a causal mask (B, H, T, T) → (B, T, d)
    fn forward(&self, x: Tensor<3>, causal: &Tensor<4, Bool>) -> Tensor<3> {
        let [b, t, d] = x.dims();
        let (h, dh) = (self.n_heads, d / self.n_heads);
        let heads = |y: Tensor<3>| y.reshape([b, t, h, dh]).swap_dims(1, 2);
        let q = heads(self.q_proj.forward(x.clone())) * (dh as f64).powf(-0.5);
        let k = heads(self.k_proj.forward(x.clone()));
        let v = heads(self.v_proj.forward(x));
        let scores = q
            .matmul(k.swap_dims(2, 3))
            .mask_fill(causal.clone(), f32::NEG_INFINITY);
        let a = softmax(scores, 3)
            .matmul(v)
            .swap_dims(1, 2)
            .reshape([b, t, d]);
        self.out_proj.forward(a)
    }
}

impl ClipMlp {
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let y = self.fc1.forward(x);
        let y = if self.quick_gelu {
            y.clone() * sigmoid(y * 1.702)
        } else {
            burn::tensor::activation::gelu(y)
        };
        self.fc2.forward(y)
    }
}

impl ClipTextModel {
    /// Token ids `(B, T)` (start token first, the highest id — end-of-text — marking the pooled
    /// position) → text embeddings `(B, projection_dim)`, not normalised (`encode_text`).
    pub fn forward(&self, ids: Tensor<2, Int>) -> Tensor<2> {
        let [b, t] = ids.dims();
        let device = ids.device();
        let tm = &self.text_model;
        let pos = crate::bert::position_ids(b, t, &device);
        let mut x = tm.embeddings.token_embedding.forward(ids.clone())
            + tm.embeddings.position_embedding.forward(pos);
        let mut m = vec![false; t * t];
        for i in 0..t {
            for j in i + 1..t {
                m[i * t + j] = true;
            }
        }
        let h = tm.encoder.layers.first().map_or(1, |l| l.self_attn.n_heads);
        let causal = Tensor::<4, Bool>::from_data(TensorData::new(m, [1, 1, t, t]), &device)
            .expand([b, h, t, t]);
        for layer in &tm.encoder.layers {
            let r = x.clone();
            x = r + layer
                .self_attn
                .forward(layer.layer_norm1.forward(x), &causal);
            let r = x.clone();
            x = r + layer.mlp.forward(layer.layer_norm2.forward(x));
        }
        let x = tm.final_layer_norm.forward(x);
        let eot = ids.argmax(1); // (B, 1)
        let [_, _, d] = x.dims();
        let idx = eot.reshape([b, 1, 1]).expand([b, 1, d]);
        let pooled = x.gather(1, idx).reshape([b, d]);
        self.text_projection.forward(pooled)
    }
}
