//! HuBERT and wav2vec 2.0 (one architecture, two checkpoint families), mirroring Hugging
//! Face's module names so checkpoints load without renaming.
//!
//! Base models: group norm in the first convolution, post-LN Transformer. Large "stable
//! layer norm" models: layer norm after every convolution, pre-LN Transformer with a final
//! layer norm. Input is the raw 16 kHz waveform in [−1, 1], normalised to zero mean and unit
//! variance only when the folder's `preprocessor_config.json` says `do_normalize`.

use std::path::Path;

use burn::module::{Module, Param};
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::store::KeyRemapper;
use burn::tensor::activation::{gelu, softmax};
use burn::tensor::module::conv1d;
use burn::tensor::ops::ConvOptions;
use burn::tensor::{Device, Tensor, TensorData};
use serde::Deserialize;

use crate::encoder::{EncoderError, Features, SpeechEncoder};

fn d_true() -> bool {
    true
}
fn d_group() -> String {
    "group".into()
}
fn d_eps() -> f64 {
    1e-5
}
fn d_gelu() -> String {
    "gelu".into()
}
fn d_128() -> usize {
    128
}
fn d_16() -> usize {
    16
}

/// `config.json` of a Hugging Face `HubertModel` / `Wav2Vec2Model` folder.
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct Wav2Vec2Config {
    #[serde(default)]
    pub model_type: String,
    pub conv_dim: Vec<usize>,
    pub conv_kernel: Vec<usize>,
    pub conv_stride: Vec<usize>,
    #[serde(default)]
    pub conv_bias: bool,
    #[serde(default = "d_group")]
    pub feat_extract_norm: String,
    #[serde(default)]
    pub do_stable_layer_norm: bool,
    /// HuBERT only: a layer norm before the feature projection (wav2vec 2.0 always has one).
    #[serde(default = "d_true")]
    pub feat_proj_layer_norm: bool,
    pub hidden_size: usize,
    pub num_hidden_layers: usize,
    pub num_attention_heads: usize,
    pub intermediate_size: usize,
    #[serde(default = "d_gelu")]
    pub hidden_act: String,
    #[serde(default = "d_eps")]
    pub layer_norm_eps: f64,
    #[serde(default = "d_128")]
    pub num_conv_pos_embeddings: usize,
    #[serde(default = "d_16")]
    pub num_conv_pos_embedding_groups: usize,
}

impl Wav2Vec2Config {
    pub fn validate(&self) -> Result<(), String> {
        let n = self.conv_dim.len();
        if n == 0 || self.conv_kernel.len() != n || self.conv_stride.len() != n {
            return Err(
                "conv_dim, conv_kernel and conv_stride must have the same non-zero length".into(),
            );
        }
        if !matches!(self.feat_extract_norm.as_str(), "group" | "layer") {
            return Err(format!(
                "feat_extract_norm {:?} (group or layer)",
                self.feat_extract_norm
            ));
        }
        if !matches!(
            self.hidden_act.as_str(),
            "gelu" | "gelu_new" | "gelu_python"
        ) {
            return Err(format!(
                "hidden_act {:?} is not supported (gelu)",
                self.hidden_act
            ));
        }
        if self.num_attention_heads == 0
            || !self.hidden_size.is_multiple_of(self.num_attention_heads)
        {
            return Err("num_attention_heads must divide hidden_size".into());
        }
        if self.num_conv_pos_embedding_groups == 0
            || !self
                .hidden_size
                .is_multiple_of(self.num_conv_pos_embedding_groups)
        {
            return Err("num_conv_pos_embedding_groups must divide hidden_size".into());
        }
        Ok(())
    }

    fn proj_layer_norm(&self) -> bool {
        self.model_type != "hubert" || self.feat_proj_layer_norm
    }

    pub fn init(&self, device: &Device) -> Wav2Vec2Model {
        let layer_norm = self.feat_extract_norm == "layer";
        let mut conv_layers = Vec::new();
        let mut cin = 1;
        for (i, ((&c, &k), &s)) in self
            .conv_dim
            .iter()
            .zip(&self.conv_kernel)
            .zip(&self.conv_stride)
            .enumerate()
        {
            let norm = (layer_norm || i == 0).then(|| ChannelNorm::new(c, !layer_norm, device));
            conv_layers.push(ConvLayer {
                conv: Conv1dConfig::new(cin, c, k)
                    .with_stride(s)
                    .with_bias(self.conv_bias)
                    .init(device),
                layer_norm: norm,
            });
            cin = c;
        }
        let d = self.hidden_size;
        let ln = |n: usize| {
            LayerNormConfig::new(n)
                .with_epsilon(self.layer_norm_eps)
                .init(device)
        };
        let k = self.num_conv_pos_embeddings;
        let g = self.num_conv_pos_embedding_groups;
        Wav2Vec2Model {
            feature_extractor: FeatureExtractor { conv_layers },
            feature_projection: FeatureProjection {
                layer_norm: self.proj_layer_norm().then(|| ln(cin)),
                projection: LinearConfig::new(cin, d).init(device),
            },
            encoder: Encoder {
                pos_conv_embed: PosConvEmbed {
                    conv: WeightNormConv {
                        weight_g: Param::from_tensor(Tensor::ones([1, 1, k], device)),
                        weight_v: Param::from_tensor(Tensor::zeros([d, d / g, k], device)),
                        bias: Param::from_tensor(Tensor::zeros([d], device)),
                        groups: g,
                    },
                },
                layer_norm: ln(d),
                layers: (0..self.num_hidden_layers)
                    .map(|_| EncoderLayer {
                        attention: Attention {
                            q_proj: LinearConfig::new(d, d).init(device),
                            k_proj: LinearConfig::new(d, d).init(device),
                            v_proj: LinearConfig::new(d, d).init(device),
                            out_proj: LinearConfig::new(d, d).init(device),
                            heads: self.num_attention_heads,
                        },
                        layer_norm: ln(d),
                        feed_forward: FeedForward {
                            intermediate_dense: LinearConfig::new(d, self.intermediate_size)
                                .init(device),
                            output_dense: LinearConfig::new(self.intermediate_size, d).init(device),
                        },
                        final_layer_norm: ln(d),
                        pre_ln: self.do_stable_layer_norm,
                    })
                    .collect(),
                pre_ln: self.do_stable_layer_norm,
            },
        }
    }
}

/// A per-channel affine norm: over time for each channel (`GroupNorm(C, C)`, the Base models'
/// first layer) or over channels at each time (`LayerNorm(C)`). Named `layer_norm` in both
/// checkpoints, so one type holds either.
#[derive(Module, Debug)]
pub struct ChannelNorm {
    pub weight: Param<Tensor<1>>,
    pub bias: Param<Tensor<1>>,
    pub over_time: bool,
}

impl ChannelNorm {
    fn new(c: usize, over_time: bool, device: &Device) -> Self {
        Self {
            weight: Param::from_tensor(Tensor::ones([c], device)),
            bias: Param::from_tensor(Tensor::zeros([c], device)),
            over_time,
        }
    }

    /// (B, C, T) → (B, C, T)
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let axis = if self.over_time { 2 } else { 1 };
        let mean = x.clone().mean_dim(axis);
        let xc = x - mean;
        let var = xc.clone().square().mean_dim(axis);
        let y = xc / (var + 1e-5).sqrt();
        let w = self.weight.val().unsqueeze_dims::<3>(&[0, 2]);
        let b = self.bias.val().unsqueeze_dims::<3>(&[0, 2]);
        y * w + b
    }
}

#[derive(Module, Debug)]
pub struct ConvLayer {
    pub conv: Conv1d,
    pub layer_norm: Option<ChannelNorm>,
}

#[derive(Module, Debug)]
pub struct FeatureExtractor {
    pub conv_layers: Vec<ConvLayer>,
}

#[derive(Module, Debug)]
pub struct FeatureProjection {
    pub layer_norm: Option<LayerNorm>,
    pub projection: Linear,
}

/// The weight-normalised grouped positional convolution (`weight = g · v / ‖v‖`, the norm
/// taken over all but the kernel axis, as `weight_norm(dim=2)`).
#[derive(Module, Debug)]
pub struct WeightNormConv {
    pub weight_g: Param<Tensor<3>>,
    pub weight_v: Param<Tensor<3>>,
    pub bias: Param<Tensor<1>>,
    pub groups: usize,
}

#[derive(Module, Debug)]
pub struct PosConvEmbed {
    pub conv: WeightNormConv,
}

impl PosConvEmbed {
    /// (B, T, d) → (B, T, d): GELU(conv) with "same" padding (an even kernel drops the last frame).
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let c = &self.conv;
        let v = c.weight_v.val();
        let [_, _, k] = v.dims();
        let norm = v.clone().square().sum_dim(0).sum_dim(1).sqrt();
        let w = v / norm * c.weight_g.val();
        let [_, t, _] = x.dims();
        let y = conv1d(
            x.swap_dims(1, 2),
            w,
            Some(c.bias.val()),
            ConvOptions::new([1], [k / 2], [1], c.groups),
        );
        let [b, d, _] = y.dims();
        gelu(y.slice([0..b, 0..d, 0..t])).swap_dims(1, 2)
    }
}

#[derive(Module, Debug)]
pub struct Attention {
    pub q_proj: Linear,
    pub k_proj: Linear,
    pub v_proj: Linear,
    pub out_proj: Linear,
    pub heads: usize,
}

/// Queries per block of [`Attention::forward`] past [`QUERY_BLOCK`] × 2 positions: Whisper's
/// 1500-position window held `(heads, T, T)` scores and their softmax at once (about 190 MB
/// of a 30 s window's peak for tiny.en); in blocks of 256 queries it holds a sixth of that.
pub const QUERY_BLOCK: usize = 256;

impl Attention {
    /// Unmasked multi-head self-attention (also Whisper's encoder's): (B, T, d) → (B, T, d)
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, t, d] = x.dims();
        let h = self.heads;
        let hd = d / h;
        let split = |y: Tensor<3>| y.reshape([b, t, h, hd]).swap_dims(1, 2);
        let q = split(self.q_proj.forward(x.clone()) * (hd as f64).powf(-0.5));
        let kt = split(self.k_proj.forward(x.clone())).swap_dims(2, 3);
        let v = split(self.v_proj.forward(x));
        let attend = |q: Tensor<4>| softmax(q.matmul(kt.clone()), 3).matmul(v.clone());
        let o = if t <= 2 * QUERY_BLOCK {
            attend(q)
        } else {
            let blocks = (0..t)
                .step_by(QUERY_BLOCK)
                .map(|s| {
                    attend(
                        q.clone()
                            .slice([0..b, 0..h, s..(s + QUERY_BLOCK).min(t), 0..hd]),
                    )
                })
                .collect();
            Tensor::cat(blocks, 2)
        };
        self.out_proj.forward(o.swap_dims(1, 2).reshape([b, t, d]))
    }
}

#[derive(Module, Debug)]
pub struct FeedForward {
    pub intermediate_dense: Linear,
    pub output_dense: Linear,
}

#[derive(Module, Debug)]
pub struct EncoderLayer {
    pub attention: Attention,
    pub layer_norm: LayerNorm,
    pub feed_forward: FeedForward,
    pub final_layer_norm: LayerNorm,
    pub pre_ln: bool,
}

impl EncoderLayer {
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let ff = |y: Tensor<3>| {
            self.feed_forward
                .output_dense
                .forward(gelu(self.feed_forward.intermediate_dense.forward(y)))
        };
        if self.pre_ln {
            let h = x.clone() + self.attention.forward(self.layer_norm.forward(x));
            h.clone() + ff(self.final_layer_norm.forward(h))
        } else {
            let h = self
                .layer_norm
                .forward(x.clone() + self.attention.forward(x));
            self.final_layer_norm.forward(h.clone() + ff(h))
        }
    }
}

#[derive(Module, Debug)]
pub struct Encoder {
    pub pos_conv_embed: PosConvEmbed,
    pub layer_norm: LayerNorm,
    pub layers: Vec<EncoderLayer>,
    pub pre_ln: bool,
}

/// The model (Hugging Face `HubertModel` / `Wav2Vec2Model` layout).
#[derive(Module, Debug)]
pub struct Wav2Vec2Model {
    pub feature_extractor: FeatureExtractor,
    pub feature_projection: FeatureProjection,
    pub encoder: Encoder,
}

impl Wav2Vec2Model {
    /// Waveform `(B, samples)` → every hidden state `(B, T, d)`: the encoder input (after the
    /// positional convolution) and each layer's output; the last is `last_hidden_state`.
    pub fn hidden_states(&self, audio: Tensor<2>) -> Vec<Tensor<3>> {
        let mut x = audio.unsqueeze_dim::<3>(1); // (B, 1, S)
        for layer in &self.feature_extractor.conv_layers {
            x = layer.conv.forward(x);
            if let Some(n) = &layer.layer_norm {
                x = n.forward(x);
            }
            x = gelu(x);
        }
        let mut h = x.swap_dims(1, 2); // (B, T, C)
        if let Some(n) = &self.feature_projection.layer_norm {
            h = n.forward(h);
        }
        h = self.feature_projection.projection.forward(h);
        h = h.clone() + self.encoder.pos_conv_embed.forward(h);
        let enc = &self.encoder;
        if !enc.pre_ln {
            h = enc.layer_norm.forward(h);
        }
        let mut states = vec![h.clone()];
        for layer in &enc.layers {
            h = layer.forward(h);
            states.push(h.clone());
        }
        if enc.pre_ln {
            let last = states.len() - 1;
            states[last] = enc.layer_norm.forward(h);
        }
        states
    }

    /// Waveform `(B, samples)` → `last_hidden_state (B, T, d)`.
    pub fn forward(&self, audio: Tensor<2>) -> Tensor<3> {
        self.hidden_states(audio)
            .pop()
            .expect("at least the input state")
    }
}

/// A loaded HuBERT / wav2vec 2.0 encoder with its folder's preprocessing.
#[derive(Debug)]
pub struct Wav2Vec2 {
    pub config: Wav2Vec2Config,
    pub model: Wav2Vec2Model,
    pub normalize: bool,
    pub device: Device,
    /// What `id()` reports: family, size and a digest of the weights file.
    pub identity: String,
}

#[derive(Deserialize)]
struct Preprocessor {
    #[serde(default)]
    do_normalize: bool,
}

fn werr(path: &Path, reason: impl std::fmt::Display) -> EncoderError {
    EncoderError::Weights {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

/// Loads a Hugging Face folder: `config.json` and `model.safetensors` or `pytorch_model.bin`
/// (keys with or without the `hubert.` / `wav2vec2.` prefix of task checkpoints; positional
/// convolution as `weight_g`/`weight_v` or `parametrizations.weight.original0/1`).
pub fn load(dir: &Path, device: &Device) -> Result<Wav2Vec2, EncoderError> {
    let cfg_path = dir.join("config.json");
    let text = std::fs::read_to_string(&cfg_path).map_err(|e| werr(&cfg_path, e))?;
    let config: Wav2Vec2Config = serde_json::from_str(&text)
        .map_err(|e| werr(&cfg_path, format!("not a HuBERT/wav2vec 2.0 config: {e}")))?;
    config.validate().map_err(|e| werr(&cfg_path, e))?;
    {
        // Parameters before any tensor is allocated: feature convolutions, projection, the
        // positional convolution and the blocks (a lower bound; enough to refuse absurd sizes).
        let mut params: u128 = 0;
        let mut c_in: u128 = 1;
        for (&c, &k) in config.conv_dim.iter().zip(&config.conv_kernel) {
            params += c_in * c as u128 * k as u128;
            c_in = c as u128;
        }
        let h = config.hidden_size as u128;
        let f = config.intermediate_size as u128;
        params += c_in * h;
        params += h * h * config.num_conv_pos_embeddings as u128
            / config.num_conv_pos_embedding_groups.max(1) as u128;
        params += config.num_hidden_layers as u128 * (4 * h * h + 2 * h * f);
        let st = dir.join("model.safetensors");
        let weights = if st.is_file() {
            st
        } else {
            dir.join("pytorch_model.bin")
        };
        crate::encoder::check_size(&cfg_path, params, &weights)?;
    }
    let pre_path = dir.join("preprocessor_config.json");
    let normalize = match std::fs::read_to_string(&pre_path) {
        Ok(t) => {
            serde_json::from_str::<Preprocessor>(&t)
                .map_err(|e| werr(&pre_path, e))?
                .do_normalize
        }
        Err(_) => false,
    };
    let mut model = config.init(device);
    let remap = KeyRemapper::new()
        .add_pattern(r"^(hubert|wav2vec2|data2vec_audio)\.", "")
        .and_then(|r| r.add_pattern(r"parametrizations\.weight\.original0", "weight_g"))
        .and_then(|r| r.add_pattern(r"parametrizations\.weight\.original1", "weight_v"))
        .expect("valid patterns");
    let path = formats::weights::load_hf_weights(&mut model, dir, remap)
        .map_err(|(path, reason)| werr(&path, reason))?;
    let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    let family = if config.model_type.is_empty() {
        "wav2vec2"
    } else {
        config.model_type.as_str()
    };
    let identity = format!(
        "{family}-{}x{}-{size}",
        config.num_hidden_layers, config.hidden_size
    );
    Ok(Wav2Vec2 {
        config,
        model: model.valid(),
        normalize,
        device: device.clone(),
        identity,
    })
}

impl Wav2Vec2 {
    fn input(&self, audio: &[f32]) -> Tensor<2> {
        let mut x = audio.to_vec();
        if self.normalize && !x.is_empty() {
            let n = x.len() as f64;
            let mean = x.iter().map(|&v| v as f64).sum::<f64>() / n;
            let var = x.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
            let s = (var + 1e-7).sqrt();
            for v in &mut x {
                *v = ((*v as f64 - mean) / s) as f32;
            }
        }
        Tensor::from_data(TensorData::new(x, [1, audio.len()]), &self.device)
    }

    /// Frames the convolutional front end produces for `samples` of audio.
    pub fn frames(&self, samples: usize) -> usize {
        let mut n = samples;
        for (&k, &s) in self.config.conv_kernel.iter().zip(&self.config.conv_stride) {
            if n < k {
                return 0;
            }
            n = (n - k) / s + 1;
        }
        n
    }

    /// Every layer's hidden state, `(T, d)` each, on request.
    pub fn all_layers(&self, audio: &[f32]) -> Result<Vec<Features>, EncoderError> {
        self.check(audio)?;
        let fps =
            crate::SPEECH_RATE as f64 / self.config.conv_stride.iter().product::<usize>() as f64;
        Ok(self
            .model
            .hidden_states(self.input(audio))
            .into_iter()
            .map(|h| Features::from_tensor(h, fps))
            .collect())
    }

    fn check(&self, audio: &[f32]) -> Result<(), EncoderError> {
        if self.frames(audio.len()) == 0 {
            return Err(EncoderError::Input(format!(
                "{} samples is shorter than the encoder's receptive field",
                audio.len()
            )));
        }
        Ok(())
    }
}

impl SpeechEncoder for Wav2Vec2 {
    fn id(&self) -> String {
        self.identity.clone()
    }
    fn dim(&self) -> usize {
        self.config.hidden_size
    }
    fn encode(&self, audio: &[f32]) -> Result<Features, EncoderError> {
        self.check(audio)?;
        let fps =
            crate::SPEECH_RATE as f64 / self.config.conv_stride.iter().product::<usize>() as f64;
        Ok(Features::from_tensor(
            self.model.forward(self.input(audio)),
            fps,
        ))
    }
}
