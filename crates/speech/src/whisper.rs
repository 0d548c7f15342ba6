//! Whisper's audio encoder (tiny, base, small, …): log-mel → two GELU convolutions →
//! positions → pre-LN Transformer → final layer norm. Loads a Hugging Face folder
//! (`config.json` + `model.safetensors`/`pytorch_model.bin`, `WhisperModel` or
//! `WhisperForConditionalGeneration`) or a CTranslate2 folder as faster-whisper uses
//! (`model.bin`, converted in memory to the same names).
//!
//! Whisper sees 30 s at a time: shorter audio is zero-padded as Whisper does (the log-mel
//! floor is taken over the padded window) and only the frames covering the audio are kept;
//! longer audio goes through overlapping 30 s windows, cross-faded where they overlap.

use std::collections::BTreeMap;
use std::path::Path;

use ::audio::Samples;
use burn::module::{Module, Param};
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig, PaddingConfig1d};
use burn::store::{KeyRemapper, ModuleSnapshot, PyTorchToBurnAdapter, SafetensorsStore};
use burn::tensor::activation::gelu;
use burn::tensor::{Device, Tensor, TensorData};
use serde::Deserialize;

use crate::align;
use crate::encoder::{EncoderError, Features, SpeechEncoder};
use crate::logmel;

/// Samples in one Whisper window (30 s at 16 kHz) and encoder frames per window.
pub const WINDOW_SAMPLES: usize = 480_000;
pub const WINDOW_FRAMES: usize = 1500;
/// Overlap between consecutive windows for long audio.
pub const OVERLAP_SAMPLES: usize = 80_000;

/// Encoder dimensions (Hugging Face `WhisperConfig` names).
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct WhisperConfig {
    pub d_model: usize,
    pub encoder_layers: usize,
    pub encoder_attention_heads: usize,
    pub encoder_ffn_dim: usize,
    #[serde(default = "mels")]
    pub num_mel_bins: usize,
    #[serde(default = "positions")]
    pub max_source_positions: usize,
}

fn mels() -> usize {
    80
}
fn positions() -> usize {
    1500
}

impl WhisperConfig {
    /// Parameters the encoder this configuration builds holds (convolutions, positions,
    /// blocks, final norm), in wide arithmetic so absurd sizes cannot overflow.
    pub fn parameters(&self) -> u128 {
        let (d, f, m) = (
            self.d_model as u128,
            self.encoder_ffn_dim as u128,
            self.num_mel_bins as u128,
        );
        let block = 4 * d * d + 4 * d + 2 * d * f + f + d + 4 * d;
        m * d * 3
            + d
            + d * d * 3
            + d
            + self.max_source_positions as u128 * d
            + self.encoder_layers as u128 * block
            + 2 * d
    }

    /// Sizes that fit together, before anything is built.
    pub fn validate(&self) -> Result<(), String> {
        if self.d_model == 0 || self.encoder_layers == 0 || self.encoder_ffn_dim == 0 {
            return Err("d_model, encoder_layers and encoder_ffn_dim must be positive".into());
        }
        if self.encoder_attention_heads == 0
            || !self.d_model.is_multiple_of(self.encoder_attention_heads)
        {
            return Err(format!(
                "d_model {} is not a multiple of {} heads",
                self.d_model, self.encoder_attention_heads
            ));
        }
        if self.num_mel_bins != logmel::N_MELS {
            return Err(format!(
                "{} mel bins; this front end computes {}",
                self.num_mel_bins,
                logmel::N_MELS
            ));
        }
        if self.max_source_positions == 0 {
            return Err("max_source_positions must be positive".into());
        }
        Ok(())
    }

    pub fn init(&self, device: &Device) -> WhisperEncoder {
        let d = self.d_model;
        let ln = || LayerNormConfig::new(d).with_epsilon(1e-5).init(device);
        WhisperEncoder {
            conv1: Conv1dConfig::new(self.num_mel_bins, d, 3)
                .with_padding(PaddingConfig1d::Explicit(1, 1))
                .init(device),
            conv2: Conv1dConfig::new(d, d, 3)
                .with_stride(2)
                .with_padding(PaddingConfig1d::Explicit(1, 1))
                .init(device),
            embed_positions: Positions {
                weight: Param::from_tensor(Tensor::zeros([self.max_source_positions, d], device)),
            },
            layers: (0..self.encoder_layers)
                .map(|_| Block {
                    self_attn: SelfAttention {
                        q_proj: LinearConfig::new(d, d).init(device),
                        k_proj: LinearConfig::new(d, d).with_bias(false).init(device),
                        v_proj: LinearConfig::new(d, d).init(device),
                        out_proj: LinearConfig::new(d, d).init(device),
                        heads: self.encoder_attention_heads,
                    },
                    self_attn_layer_norm: ln(),
                    fc1: LinearConfig::new(d, self.encoder_ffn_dim).init(device),
                    fc2: LinearConfig::new(self.encoder_ffn_dim, d).init(device),
                    final_layer_norm: ln(),
                })
                .collect(),
            layer_norm: ln(),
        }
    }
}

#[derive(Module, Debug)]
pub struct Positions {
    pub weight: Param<Tensor<2>>,
}

/// The same attention as HuBERT's, under Whisper's names.
pub type SelfAttention = crate::wav2vec2::Attention;

#[derive(Module, Debug)]
pub struct Block {
    pub self_attn: SelfAttention,
    pub self_attn_layer_norm: LayerNorm,
    pub fc1: Linear,
    pub fc2: Linear,
    pub final_layer_norm: LayerNorm,
}

/// The encoder, names as in Hugging Face's `WhisperEncoder`.
#[derive(Module, Debug)]
pub struct WhisperEncoder {
    pub conv1: Conv1d,
    pub conv2: Conv1d,
    pub embed_positions: Positions,
    pub layers: Vec<Block>,
    pub layer_norm: LayerNorm,
}

impl WhisperEncoder {
    /// Log-mel `(B, 80, 3000)` → `(B, 1500, d)`.
    pub fn forward(&self, mel: Tensor<3>) -> Tensor<3> {
        let x = gelu(self.conv1.forward(mel));
        let x = gelu(self.conv2.forward(x)).swap_dims(1, 2); // (B, T, d)
        let [_, t, d] = x.dims();
        let pos = self.embed_positions.weight.val().slice([0..t, 0..d]);
        let mut h = x + pos.unsqueeze::<3>();
        for b in &self.layers {
            h = h.clone() + b.self_attn.forward(b.self_attn_layer_norm.forward(h));
            h = h.clone()
                + b.fc2
                    .forward(gelu(b.fc1.forward(b.final_layer_norm.forward(h))));
        }
        self.layer_norm.forward(h)
    }
}

/// How much of Whisper's 30 s window is encoded for audio shorter than it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Window {
    /// Whisper's own: every clip is padded to 30 s and all 1500 positions are encoded.
    Full,
    /// Only the positions covering the audio plus `context` positions (20 ms each) of the
    /// padding after it are encoded; the log-mel is still computed over the padded 30 s, so
    /// its floor is Whisper's. Not Whisper's behaviour (attention no longer sees the rest of
    /// the padding), so features move a little: an explicit option, recorded in the
    /// encoder's id and so in every cache key and run.
    Trimmed { context: usize },
}

/// The context kept after the audio by `whisper-trim` (1 s).
pub const TRIM_CONTEXT: usize = 50;

/// A loaded Whisper encoder.
#[derive(Debug)]
pub struct Whisper {
    pub config: WhisperConfig,
    pub model: WhisperEncoder,
    pub device: Device,
    pub identity: String,
    pub window: Window,
}

fn werr(path: &Path, reason: impl std::fmt::Display) -> EncoderError {
    EncoderError::Weights {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

/// A tensor read from a CTranslate2 file, as f32.
struct Ct2Tensor {
    dims: Vec<usize>,
    data: Vec<f32>,
}

/// Parses a CTranslate2 `model.bin` (format versions 3–6: named variables with rank, dims and
/// dtype, then aliases).
fn read_ct2(path: &Path) -> Result<BTreeMap<String, Ct2Tensor>, EncoderError> {
    let b = std::fs::read(path).map_err(|e| werr(path, e))?;
    let bad = |r: &str| werr(path, format!("not a CTranslate2 model: {r}"));
    let mut o = 0usize;
    let take = |o: &mut usize, n: usize| -> Result<&[u8], EncoderError> {
        let s = b.get(*o..*o + n).ok_or_else(|| bad("truncated"))?;
        *o += n;
        Ok(s)
    };
    let u32_ = |o: &mut usize| -> Result<u32, EncoderError> {
        Ok(u32::from_le_bytes(take(o, 4)?.try_into().expect("4")))
    };
    let u16_ = |o: &mut usize| -> Result<u16, EncoderError> {
        Ok(u16::from_le_bytes(take(o, 2)?.try_into().expect("2")))
    };
    let string = |o: &mut usize| -> Result<String, EncoderError> {
        let n = u16_(o)? as usize;
        let s = take(o, n)?;
        Ok(String::from_utf8_lossy(s)
            .trim_end_matches('\0')
            .to_string())
    };
    let version = u32_(&mut o)?;
    if !(3..=6).contains(&version) {
        return Err(bad(&format!(
            "binary version {version}, this reader knows 3–6"
        )));
    }
    let _spec = string(&mut o)?;
    let _revision = u32_(&mut o)?;
    let n = u32_(&mut o)?;
    let mut out = BTreeMap::new();
    for _ in 0..n {
        let name = string(&mut o)?;
        let rank = take(&mut o, 1)?[0] as usize;
        let mut dims = Vec::with_capacity(rank);
        for _ in 0..rank {
            dims.push(u32_(&mut o)? as usize);
        }
        let dtype = take(&mut o, 1)?[0];
        let nbytes = u32_(&mut o)? as usize;
        let raw = take(&mut o, nbytes)?;
        // Only the encoder is used: the decoder's variables (three quarters of tiny.en, 115 MB
        // as floats) are skipped unread.
        if !name.starts_with("encoder/") {
            continue;
        }
        let data = ct2_values(path, &name, dtype, raw)?;
        // What the rest reads is sliced by `dims`: they must describe the values exactly.
        let want = dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
        if want != Some(data.len()) {
            return Err(bad(&format!(
                "{name}: dims {dims:?} need {} values, the file holds {}",
                want.map_or("too many".to_string(), |w| w.to_string()),
                data.len()
            )));
        }
        out.insert(name, Ct2Tensor { dims, data });
    }
    Ok(out)
}

/// Variable `name`'s raw bytes of CTranslate2 dtype `dtype` (0 f32, 1 i8, 2 i16, 3 i32,
/// 4 f16, 5 bf16) as floats; int8-quantised encoder weights are refused.
fn ct2_values(path: &Path, name: &str, dtype: u8, raw: &[u8]) -> Result<Vec<f32>, EncoderError> {
    let values = match dtype {
        0 => raw
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4")))
            .collect(),
        4 => raw
            .chunks_exact(2)
            .map(|c| half::f16::from_le_bytes(c.try_into().expect("2")).to_f32())
            .collect(),
        5 => raw
            .chunks_exact(2)
            .map(|c| half::bf16::from_le_bytes(c.try_into().expect("2")).to_f32())
            .collect(),
        2 => raw
            .chunks_exact(2)
            .map(|c| i16::from_le_bytes(c.try_into().expect("2")) as f32)
            .collect(),
        3 => raw
            .chunks_exact(4)
            .map(|c| i32::from_le_bytes(c.try_into().expect("4")) as f32)
            .collect(),
        1 => {
            if name.starts_with("encoder/") && name.ends_with("weight") {
                return Err(werr(
                    path,
                    format!(
                        "{name}: int8-quantised weights are not supported; convert with --quantization float16 or float32"
                    ),
                ));
            }
            raw.iter().map(|&v| v as i8 as f32).collect()
        }
        d => {
            return Err(werr(
                path,
                format!("not a CTranslate2 model: {name}: unknown dtype {d}"),
            ));
        }
    };
    Ok(values)
}

/// Hugging Face name ← CTranslate2 name of the encoder's tensors outside the layers, copied
/// as they are.
const CT2_TOP: [(&str, &str); 7] = [
    ("conv1.weight", "encoder/conv1/weight"),
    ("conv1.bias", "encoder/conv1/bias"),
    ("conv2.weight", "encoder/conv2/weight"),
    ("conv2.bias", "encoder/conv2/bias"),
    (
        "embed_positions.weight",
        "encoder/position_encodings/encodings",
    ),
    ("layer_norm.weight", "encoder/layer_norm/gamma"),
    ("layer_norm.bias", "encoder/layer_norm/beta"),
];

/// The same for each layer's tensors (`layers.{i}.` ← `encoder/layer_{i}/`), the fused q/k/v
/// projection apart.
const CT2_LAYER: [(&str, &str); 10] = [
    (
        "self_attn_layer_norm.weight",
        "self_attention/layer_norm/gamma",
    ),
    (
        "self_attn_layer_norm.bias",
        "self_attention/layer_norm/beta",
    ),
    ("final_layer_norm.weight", "ffn/layer_norm/gamma"),
    ("final_layer_norm.bias", "ffn/layer_norm/beta"),
    ("fc1.weight", "ffn/linear_0/weight"),
    ("fc1.bias", "ffn/linear_0/bias"),
    ("fc2.weight", "ffn/linear_1/weight"),
    ("fc2.bias", "ffn/linear_1/bias"),
    (
        "self_attn.out_proj.weight",
        "self_attention/linear_1/weight",
    ),
    ("self_attn.out_proj.bias", "self_attention/linear_1/bias"),
];

/// A converted tensor: Hugging Face name, shape, values.
type HfTensor = (String, Vec<usize>, Vec<f32>);

/// CTranslate2 encoder variables → Hugging Face names (fused q/k/v split), plus the config.
fn ct2_to_hf(
    path: &Path,
    vars: &BTreeMap<String, Ct2Tensor>,
) -> Result<(WhisperConfig, Vec<u8>), EncoderError> {
    let get = |n: &str| {
        vars.get(n)
            .ok_or_else(|| werr(path, format!("missing variable {n}")))
    };
    let config = ct2_config(path, vars)?;
    let d = config.d_model;
    let mut t: Vec<HfTensor> = Vec::new();
    let copy = |name: String, src: &str| -> Result<HfTensor, EncoderError> {
        let v = get(src)?;
        Ok((name, v.dims.clone(), v.data.clone()))
    };
    for (name, src) in CT2_TOP {
        t.push(copy(name.into(), src)?);
    }
    for i in 0..config.encoder_layers {
        for (name, src) in CT2_LAYER {
            t.push(copy(
                format!("layers.{i}.{name}"),
                &format!("encoder/layer_{i}/{src}"),
            )?);
        }
        let p = format!("encoder/layer_{i}/self_attention/linear_0");
        let qkv = get(&format!("{p}/weight"))?;
        let qkv_b = get(&format!("{p}/bias"))?;
        t.extend(split_qkv(path, &p, qkv, qkv_b, d, i)?);
    }
    let views = t.iter().map(|(n, d, v)| (n.as_str(), &d[..], &v[..]));
    let bytes = formats::safetensors::write_f32(views).map_err(|e| werr(path, e))?;
    Ok((config, bytes))
}

/// The encoder's sizes, read from the shapes of its CTranslate2 variables.
fn ct2_config(
    path: &Path,
    vars: &BTreeMap<String, Ct2Tensor>,
) -> Result<WhisperConfig, EncoderError> {
    // Dimension `i` of variable `n`, or an error naming it when it is missing or its rank is
    // too low.
    let dim = |n: &str, i: usize| -> Result<usize, EncoderError> {
        let v = (vars.get(n)).ok_or_else(|| werr(path, format!("missing variable {n}")))?;
        v.dims.get(i).copied().ok_or_else(|| {
            werr(
                path,
                format!("{n} has rank {}, needs at least {}", v.dims.len(), i + 1),
            )
        })
    };
    let heads = (vars.get("encoder/num_heads"))
        .ok_or_else(|| werr(path, "missing variable encoder/num_heads"))?
        .data
        .first()
        .copied()
        .unwrap_or(0.0) as usize;
    let layers = (0..)
        .take_while(|i| vars.contains_key(&format!("encoder/layer_{i}/ffn/linear_0/weight")))
        .count();
    Ok(WhisperConfig {
        d_model: dim("encoder/conv1/weight", 0)?,
        encoder_layers: layers,
        encoder_attention_heads: heads,
        encoder_ffn_dim: dim("encoder/layer_0/ffn/linear_0/weight", 0)?,
        num_mel_bins: dim("encoder/conv1/weight", 1)?,
        max_source_positions: dim("encoder/position_encodings/encodings", 0)?,
    })
}

/// Layer `i`'s fused q/k/v projection `p` (`(3d, d)` with a `(3d,)` bias) as Hugging Face's
/// three; `k_proj` has no bias there.
fn split_qkv(
    path: &Path,
    p: &str,
    qkv: &Ct2Tensor,
    qkv_b: &Ct2Tensor,
    d: usize,
    i: usize,
) -> Result<Vec<HfTensor>, EncoderError> {
    if qkv.dims != [3 * d, d] || qkv_b.dims != [3 * d] {
        return Err(werr(
            path,
            format!(
                "{p}: fused q/k/v is {:?} with bias {:?}, want [{}, {d}] and [{}]",
                qkv.dims,
                qkv_b.dims,
                3 * d,
                3 * d
            ),
        ));
    }
    let mut t = Vec::new();
    for (k, name) in ["q_proj", "k_proj", "v_proj"].iter().enumerate() {
        let h = format!("layers.{i}.self_attn.{name}");
        let w = qkv.data[k * d * d..(k + 1) * d * d].to_vec();
        t.push((format!("{h}.weight"), vec![d, d], w));
        if *name != "k_proj" {
            let b = qkv_b.data[k * d..(k + 1) * d].to_vec();
            t.push((format!("{h}.bias"), vec![d], b));
        }
    }
    Ok(t)
}

/// Loads a Hugging Face or CTranslate2 Whisper folder.
pub fn load(dir: &Path, device: &Device) -> Result<Whisper, EncoderError> {
    let ct2 = dir.join("model.bin");
    let remap = KeyRemapper::new()
        .add_pattern(r"^(model\.)?encoder\.", "")
        .expect("valid pattern");
    let (config, mut model, path) = if ct2.is_file() {
        let vars = read_ct2(&ct2)?;
        let (config, bytes) = ct2_to_hf(&ct2, &vars)?;
        config.validate().map_err(|e| werr(&ct2, e))?;
        crate::encoder::check_size(&ct2, config.parameters(), &ct2)?;
        let mut model = config.init(device);
        let mut store = SafetensorsStore::from_bytes(Some(bytes))
            .with_from_adapter(PyTorchToBurnAdapter)
            .allow_partial(true)
            .validate(false);
        let r = model.load_from(&mut store).map_err(|e| werr(&ct2, e))?;
        crate::encoder::check_loaded(&ct2, &r)?;
        (config, model, ct2)
    } else {
        let cfg_path = dir.join("config.json");
        let text = std::fs::read_to_string(&cfg_path).map_err(|e| werr(&cfg_path, e))?;
        let config: WhisperConfig = serde_json::from_str(&text)
            .map_err(|e| werr(&cfg_path, format!("not a Whisper config: {e}")))?;
        config.validate().map_err(|e| werr(&cfg_path, e))?;
        let st = dir.join("model.safetensors");
        let pt = dir.join("pytorch_model.bin");
        if !st.is_file() && !pt.is_file() {
            return Err(werr(
                dir,
                "no model.bin (CTranslate2), model.safetensors or pytorch_model.bin",
            ));
        }
        let weights = if st.is_file() { &st } else { &pt };
        crate::encoder::check_size(&cfg_path, config.parameters(), weights)?;
        let mut model = config.init(device);
        let path = formats::weights::load_hf_weights(&mut model, dir, remap)
            .map_err(|(path, reason)| werr(&path, reason))?;
        (config, model, path)
    };
    if config.num_mel_bins != logmel::N_MELS {
        return Err(werr(
            &path,
            format!(
                "{} mel bins; this front end computes {}",
                config.num_mel_bins,
                logmel::N_MELS
            ),
        ));
    }
    model = model.valid();
    let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    let identity = format!(
        "whisper-{}x{}-{size}",
        config.encoder_layers, config.d_model
    );
    Ok(Whisper {
        config,
        model,
        device: device.clone(),
        identity,
        window: Window::Full,
    })
}

impl Whisper {
    /// The same encoder with another windowing for short audio.
    pub fn with_window(mut self, window: Window) -> Self {
        self.window = window;
        self
    }

    /// One window of at most 30 s → its `(frames, d)` features (frames = mel frames / 2).
    pub fn encode_window(&self, audio: &[f32]) -> Vec<f32> {
        let mut padded = audio[..audio.len().min(WINDOW_SAMPLES)].to_vec();
        let valid_mel = padded.len() / logmel::HOP;
        // Whisper pads by 30 s of silence before the log-mel, then keeps 3000 frames.
        padded.resize(padded.len() + WINDOW_SAMPLES, 0.0);
        let (mel, frames) = logmel::log_mel(&padded);
        let keep = valid_mel.div_ceil(2).clamp(1, WINDOW_FRAMES);
        let n_mel = match self.window {
            Window::Full => 2 * WINDOW_FRAMES,
            Window::Trimmed { context } => 2 * (keep + context).min(WINDOW_FRAMES),
        };
        let mut chan = vec![0.0f32; logmel::N_MELS * n_mel];
        for f in 0..n_mel.min(frames) {
            for m in 0..logmel::N_MELS {
                chan[m * n_mel + f] = mel[f * logmel::N_MELS + m];
            }
        }
        let x = Tensor::<3>::from_data(
            TensorData::new(chan, [1, logmel::N_MELS, n_mel]),
            &self.device,
        );
        let h = self.model.forward(x);
        let d = self.config.d_model;
        let all = h
            .into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .expect("f32");
        all[..keep * d].to_vec()
    }
}

impl SpeechEncoder for Whisper {
    fn id(&self) -> String {
        match self.window {
            Window::Full => self.identity.clone(),
            Window::Trimmed { context } => format!("{}-trim{context}", self.identity),
        }
    }
    fn dim(&self) -> usize {
        self.config.d_model
    }
    fn encode(&self, audio: &[f32]) -> Result<Features, EncoderError> {
        if audio.len() < logmel::HOP {
            return Err(EncoderError::Input(format!(
                "{} samples is shorter than one 10 ms hop",
                audio.len()
            )));
        }
        let d = self.config.d_model;
        let fps = 50.0;
        let spf = 2 * logmel::HOP; // samples per encoder frame
        if audio.len() <= WINDOW_SAMPLES {
            let data = self.encode_window(audio);
            return Ok(Features {
                frames: data.len() / d,
                data,
                dim: d,
                fps,
            });
        }
        let total = audio.len() / spf;
        let mut sink = Collect(Vec::with_capacity(total * d));
        self.overlap_add(Samples::Memory(audio), &mut sink)?;
        Ok(Features {
            data: sink.0,
            frames: total,
            dim: d,
            fps,
        })
    }

    /// Past 30 s the 50 Hz features are interpolated to `frames` as the windows finish, so
    /// only one window's span is held at 50 Hz (an hour at 50 Hz would be 276 MB beside the
    /// 138 MB at 25 fps); the values are bit-identical to `encode(audio)?.to_frames(frames)`.
    fn encode_frames(&self, audio: &[f32], frames: usize) -> Result<Features, EncoderError> {
        self.encode_samples(Samples::Memory(audio), frames)
    }

    /// Past 30 s a spooled file is read one window at a time: an hour's 230 MB of samples are
    /// never held (`cli generate`); the values are those of the samples in memory.
    fn encode_samples(&self, audio: Samples<'_>, frames: usize) -> Result<Features, EncoderError> {
        if audio.len() <= WINDOW_SAMPLES {
            return Ok(self.encode(&audio.to_vec()?)?.to_frames(frames));
        }
        let total = audio.len() / (2 * logmel::HOP);
        let d = self.config.d_model;
        let mut sink = align::Resampler::new(total, frames, d);
        self.overlap_add(audio, &mut sink)?;
        Ok(Features {
            data: sink.finish(),
            frames,
            dim: d,
            fps: 50.0 * frames as f64 / total as f64,
        })
    }
}

/// Collects finished frames as they are.
struct Collect(Vec<f32>);

impl align::FrameSink for Collect {
    fn push(&mut self, frame: &[f32]) {
        self.0.extend_from_slice(frame);
    }
}

impl Whisper {
    /// Audio longer than one window: 30 s windows every 25 s, each window's features ramped
    /// in and out over the 5 s overlap, summed and divided by the summed ramps. Frames that no
    /// later window reaches are finished and go to `sink` in order.
    fn overlap_add(
        &self,
        audio: Samples<'_>,
        sink: &mut dyn align::FrameSink,
    ) -> Result<(), EncoderError> {
        let d = self.config.d_model;
        let spf = 2 * logmel::HOP; // samples per encoder frame
        let total = audio.len() / spf;
        let hop = WINDOW_SAMPLES - OVERLAP_SAMPLES;
        let ramp = OVERLAP_SAMPLES / spf;
        // Frames [base, base + weight.len()) are held.
        let (mut base, mut acc, mut weight) = (0usize, Vec::<f32>::new(), Vec::<f32>::new());
        let (mut start, mut window) = (0, Vec::with_capacity(WINDOW_SAMPLES));
        loop {
            let end = (start + WINDOW_SAMPLES).min(audio.len());
            audio.read(start, end, &mut window)?;
            let w = self.encode_window(&window);
            let f0 = start / spf;
            let n = (w.len() / d).min(total - f0);
            let held = f0 + n - base;
            if weight.len() < held {
                weight.resize(held, 0.0);
                acc.resize(held * d, 0.0);
            }
            for i in 0..n {
                let up = if start > 0 {
                    ((i + 1) as f32 / (ramp + 1) as f32).min(1.0)
                } else {
                    1.0
                };
                let down = if end < audio.len() {
                    ((n - i) as f32 / (ramp + 1) as f32).min(1.0)
                } else {
                    1.0
                };
                let wt = up.min(down);
                let j = f0 + i - base;
                weight[j] += wt;
                for c in 0..d {
                    acc[j * d + c] += wt * w[i * d + c];
                }
            }
            let last = end >= audio.len();
            // The next window starts at frame (start + hop) / spf: everything before it is final.
            let done = if last {
                weight.len()
            } else {
                ((start + hop) / spf - base).min(weight.len())
            };
            for (j, w) in weight[..done].iter().enumerate() {
                let w = w.max(1e-12);
                let row = &mut acc[j * d..(j + 1) * d];
                for v in row.iter_mut() {
                    *v /= w;
                }
                sink.push(row);
            }
            acc.drain(..done * d);
            weight.drain(..done);
            base += done;
            if last {
                return Ok(());
            }
            start += hop;
        }
    }
}
