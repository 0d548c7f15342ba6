//! The encoder registries: the speech and text encoders a run names, with their defaults.

use std::path::{Path, PathBuf};

use burn::tensor::{Device, Tensor, TensorData};
use speech::{LogMelEncoder, SpeechEncoder};
use text::TextEncoder;

use crate::bail;
use crate::error::{Context, Result};

/// A deterministic frozen sentence encoder for machines without MiniLM or CLIP weights:
/// every word a seeded random unit vector, a sentence the normalised mean of its words.
pub struct HashedText {
    pub dim: usize,
}

impl TextEncoder for HashedText {
    fn id(&self) -> String {
        format!("hashed-bow:{}", self.dim)
    }
    fn dim(&self) -> usize {
        self.dim
    }
    fn encode(&self, sentences: &[&str], device: &Device) -> Result<Tensor<2>, text::TextError> {
        use rand::{Rng, SeedableRng};
        use rand_chacha::ChaCha8Rng;
        let mut out = Vec::with_capacity(sentences.len() * self.dim);
        for s in sentences {
            let mut v = vec![0.0f32; self.dim];
            for w in text::encoder::words(s) {
                let mut rng = ChaCha8Rng::seed_from_u64(corpus::text::fnv1a(w.as_bytes()));
                for x in &mut v {
                    *x += rng.gen_range(-1.0f32..1.0);
                }
            }
            let n = v.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-6);
            out.extend(v.iter().map(|x| x / n));
        }
        Ok(Tensor::from_data(
            TensorData::new(out, [sentences.len(), self.dim]),
            device,
        ))
    }
}

/// The text encoder a run names (`auto` picks MiniLM when its files are there).
pub fn text_encoder(
    name: &str,
    weights: Option<&Path>,
    device: &Device,
) -> Result<(String, Box<dyn TextEncoder>)> {
    let minilm_dir = weights
        .map(Path::to_path_buf)
        .unwrap_or_else(default_minilm_dir);
    match name {
        "auto" if minilm_in(&minilm_dir) => text_encoder("minilm", Some(&minilm_dir), device),
        "auto" | "hashed" => Ok(("hashed".into(), Box::new(HashedText { dim: 64 }))),
        "minilm" => {
            let m = text::load_minilm(&minilm_dir, device)
                .with_context(|| format!("loading MiniLM from {}", minilm_dir.display()))?;
            Ok(("minilm".into(), Box::new(m)))
        }
        "clip" => {
            let dir = weights
                .context("--text clip needs --text-weights DIR (a Hugging Face CLIP folder)")?;
            let m = text::load_clip(dir, device)
                .with_context(|| format!("loading CLIP from {}", dir.display()))?;
            Ok(("clip".into(), Box::new(m)))
        }
        other => bail!("unknown text encoder {other:?}: auto, minilm, clip or hashed"),
    }
}

/// Whether `dir` holds a Whisper model (CTranslate2 `model.bin` or a Hugging Face folder):
/// what `auto` looks for.
fn whisper_in(dir: &Path) -> bool {
    dir.join("model.bin").is_file() || dir.join("config.json").is_file()
}

/// Whether `dir` holds a MiniLM model (a Hugging Face folder): what `auto` looks for.
fn minilm_in(dir: &Path) -> bool {
    dir.join("config.json").is_file()
}

/// Refuses weights (given by `flag`) that speech encoder `name` would not load: `logmel` has
/// none, and `auto` given a folder without a Whisper model would fall back to it. (Runs are
/// checked where their flags enter, so a run written before this check still loads.)
pub fn check_speech_weights(flag: &str, name: &str, weights: Option<&Path>) -> Result<()> {
    let model = (
        whisper_in as fn(&Path) -> bool,
        "Whisper model (model.bin or config.json)",
    );
    check_weights(flag, name, weights, "logmel", model)
}

/// As [`check_speech_weights`] for text encoder `name`: `hashed` has no weights, and `auto`
/// falls back to it without a MiniLM model in the folder.
pub fn check_text_weights(flag: &str, name: &str, weights: Option<&Path>) -> Result<()> {
    let model = (minilm_in as fn(&Path) -> bool, "MiniLM model (config.json)");
    check_weights(flag, name, weights, "hashed", model)
}

/// The check of both: `plain` is the encoder without weights that `auto` falls back to when
/// `model.0` finds no model (described by `model.1`) in the folder.
fn check_weights(
    flag: &str,
    name: &str,
    weights: Option<&Path>,
    plain: &str,
    model: (fn(&Path) -> bool, &str),
) -> Result<()> {
    let Some(w) = weights else { return Ok(()) };
    if name == plain {
        bail!(
            "{flag} {}: not read by {plain} (it has no weights)",
            w.display()
        );
    }
    if name == "auto" && !(model.0)(w) {
        bail!(
            "{flag} {}: no {} there; auto would fall back to {plain}, which has no weights",
            w.display(),
            model.1
        );
    }
    Ok(())
}

/// `$VAR` when set, else `$HOME/.cache/vqface/NAME` (where `tools/setup.sh` puts things).
pub fn cache_path(var: &str, name: &str) -> PathBuf {
    std::env::var_os(var).map(PathBuf::from).unwrap_or_else(|| {
        PathBuf::from(std::env::var_os("HOME").unwrap_or_else(|| "/root".into()))
            .join(".cache/vqface")
            .join(name)
    })
}

/// The Whisper tiny.en folder that tools/setup.sh fills.
pub fn default_whisper_dir() -> PathBuf {
    cache_path("VQFACE_WHISPER_DIR", "whisper-tiny.en")
}

/// The MiniLM folder that tools/setup.sh fills.
pub fn default_minilm_dir() -> PathBuf {
    cache_path("VQFACE_MINILM_DIR", "all-MiniLM-L6-v2")
}

/// Where speech features are cached.
pub fn feature_cache_dir() -> PathBuf {
    cache_path("VQFACE_CACHE_DIR", "features")
}

/// The speech encoder a run names: `auto` is Whisper tiny with the trimmed window
/// (`whisper-trim`) when its files are found (see `tools/setup.sh`), else `logmel`; `hubert`,
/// `wav2vec2`, `whisper` (Whisper's own 30 s window) and `whisper-trim` load `weights`.
pub fn speech_encoder(
    name: &str,
    weights: Option<&Path>,
    device: &Device,
) -> Result<(String, Box<dyn SpeechEncoder>)> {
    let whisper_dir = weights
        .map(Path::to_path_buf)
        .unwrap_or_else(default_whisper_dir);
    match name {
        "auto" if whisper_in(&whisper_dir) => {
            speech_encoder("whisper-trim", Some(&whisper_dir), device)
        }
        "auto" | "logmel" => Ok(("logmel".into(), Box::new(LogMelEncoder))),
        "whisper" | "whisper-trim" => {
            let w = speech::whisper::load(&whisper_dir, device)
                .with_context(|| format!("loading Whisper from {}", whisper_dir.display()))?;
            // `whisper-trim` encodes the audio plus 1 s of Whisper's padding instead of the
            // whole 30 s window (see `speech::whisper::Window`): ~15× cheaper for 2 s clips.
            let w = if name == "whisper-trim" {
                w.with_window(speech::whisper::Window::Trimmed {
                    context: speech::whisper::TRIM_CONTEXT,
                })
            } else {
                w
            };
            Ok((name.into(), Box::new(w)))
        }
        "hubert" | "wav2vec2" => {
            let dir = weights.with_context(|| {
                format!("--speech {name} needs --speech-weights DIR (a Hugging Face model folder)")
            })?;
            let m = speech::wav2vec2::load(dir, device)
                .with_context(|| format!("loading {name} from {}", dir.display()))?;
            Ok((name.into(), Box::new(m)))
        }
        other => {
            bail!(
                "unknown speech encoder {other:?}: auto, logmel, whisper, whisper-trim, hubert or wav2vec2"
            )
        }
    }
}
