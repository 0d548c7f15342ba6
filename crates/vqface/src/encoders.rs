//! The encoder registries: the speech and text encoders a run names, with their defaults.

use std::path::{Path, PathBuf};

use burn::tensor::{Device, Tensor, TensorData};
use speech::{LogMelEncoder, SpeechEncoder};
use text::TextEncoder;

use serde::{Deserialize, Serialize};

use crate::bail;
use crate::error::{Context, Result};

/// A speech encoder a run names. `Auto` is resolved when a run is made (`WhisperTrim` when
/// Whisper tiny is found, else `Logmel`), so a run records what it used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SpeechKind {
    Auto,
    Logmel,
    /// Whisper's own 30 s window.
    Whisper,
    /// Whisper on the audio plus 1 s of its padding.
    WhisperTrim,
    Hubert,
    Wav2vec2,
}

/// A text encoder a run names. `Auto` is resolved when a run is made (`Minilm` when found,
/// else `Hashed`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TextKind {
    Auto,
    Minilm,
    Clip,
    Hashed,
}

/// Name, `FromStr` and `Display` of a kind enum, from one table of its variants.
macro_rules! named_kind {
    ($ty:ident, $what:literal, $($v:ident => $n:literal),+ $(,)?) => {
        impl $ty {
            pub const ALL: &'static [$ty] = &[$($ty::$v),+];

            /// The name on the command line and in `run.json`.
            pub fn name(self) -> &'static str {
                match self {
                    $($ty::$v => $n),+
                }
            }
        }

        impl std::fmt::Display for $ty {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }

        impl std::str::FromStr for $ty {
            type Err = String;

            fn from_str(s: &str) -> std::result::Result<Self, String> {
                Self::ALL.iter().copied().find(|k| k.name() == s).ok_or_else(|| {
                    let names: Vec<&str> = Self::ALL.iter().map(|k| k.name()).collect();
                    format!(concat!("unknown ", $what, " {:?}: {}"), s, names.join(", "))
                })
            }
        }
    };
}

named_kind!(SpeechKind, "speech encoder",
    Auto => "auto", Logmel => "logmel", Whisper => "whisper", WhisperTrim => "whisper-trim",
    Hubert => "hubert", Wav2vec2 => "wav2vec2");
named_kind!(TextKind, "text encoder",
    Auto => "auto", Minilm => "minilm", Clip => "clip", Hashed => "hashed");

impl SpeechKind {
    /// Whether the encoder loads a Hugging Face wav2vec 2.0-family folder.
    pub fn is_wav2vec2_family(self) -> bool {
        matches!(self, SpeechKind::Hubert | SpeechKind::Wav2vec2)
    }
}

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

/// The text encoder a run names (`Auto` picks MiniLM when its files are there), with the
/// kind it resolved to.
pub fn text_encoder(
    kind: TextKind,
    weights: Option<&Path>,
    device: &Device,
) -> Result<(TextKind, Box<dyn TextEncoder>)> {
    let minilm_dir = weights
        .map(Path::to_path_buf)
        .unwrap_or_else(default_minilm_dir);
    match kind {
        TextKind::Auto if minilm_in(&minilm_dir) => {
            text_encoder(TextKind::Minilm, Some(&minilm_dir), device)
        }
        TextKind::Auto | TextKind::Hashed => {
            Ok((TextKind::Hashed, Box::new(HashedText { dim: 64 })))
        }
        TextKind::Minilm => {
            let m = text::load_minilm(&minilm_dir, device)
                .with_context(|| format!("loading MiniLM from {}", minilm_dir.display()))?;
            Ok((TextKind::Minilm, Box::new(m)))
        }
        TextKind::Clip => {
            let dir = weights
                .context("--text clip needs --text-weights DIR (a Hugging Face CLIP folder)")?;
            let m = text::load_clip(dir, device)
                .with_context(|| format!("loading CLIP from {}", dir.display()))?;
            Ok((TextKind::Clip, Box::new(m)))
        }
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

/// Refuses weights (given by `flag`) that speech encoder `kind` would not load: `logmel` has
/// none, and `auto` given a folder without a Whisper model would fall back to it. (Runs are
/// checked where their flags enter, so a run written before this check still loads.)
pub fn check_speech_weights(flag: &str, kind: SpeechKind, weights: Option<&Path>) -> Result<()> {
    let (plain, auto) = (kind == SpeechKind::Logmel, kind == SpeechKind::Auto);
    check_weights(flag, weights, &LOGMEL, plain, auto)
}

/// As [`check_speech_weights`] for text encoder `kind`: `hashed` has no weights, and `auto`
/// falls back to it without a MiniLM model in the folder.
pub fn check_text_weights(flag: &str, kind: TextKind, weights: Option<&Path>) -> Result<()> {
    let (plain, auto) = (kind == TextKind::Hashed, kind == TextKind::Auto);
    check_weights(flag, weights, &HASHED, plain, auto)
}

/// An encoder without weights (`name`) that `auto` falls back to when `found` sees no `model`
/// in the folder.
struct Plain {
    name: &'static str,
    found: fn(&Path) -> bool,
    model: &'static str,
}

const LOGMEL: Plain = Plain {
    name: "logmel",
    found: whisper_in,
    model: "Whisper model (model.bin or config.json)",
};

const HASHED: Plain = Plain {
    name: "hashed",
    found: minilm_in,
    model: "MiniLM model (config.json)",
};

/// The check of both: `is_plain` when the kind asked for is `plain` itself, `is_auto` when it
/// is `auto`.
fn check_weights(
    flag: &str,
    weights: Option<&Path>,
    plain: &Plain,
    is_plain: bool,
    is_auto: bool,
) -> Result<()> {
    let Some(w) = weights else { return Ok(()) };
    if is_plain {
        bail!(
            "{flag} {}: not read by {} (it has no weights)",
            w.display(),
            plain.name
        );
    }
    if is_auto && !(plain.found)(w) {
        bail!(
            "{flag} {}: no {} there; auto would fall back to {}, which has no weights",
            w.display(),
            plain.model,
            plain.name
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

/// The speech encoder a run names, with the kind it resolved to: `Auto` is Whisper tiny with
/// the trimmed window (`WhisperTrim`) when its files are found (see `tools/setup.sh`), else
/// `Logmel`; `Hubert`, `Wav2vec2`, `Whisper` (Whisper's own 30 s window) and `WhisperTrim`
/// load `weights`.
pub fn speech_encoder(
    kind: SpeechKind,
    weights: Option<&Path>,
    device: &Device,
) -> Result<(SpeechKind, Box<dyn SpeechEncoder>)> {
    let whisper_dir = weights
        .map(Path::to_path_buf)
        .unwrap_or_else(default_whisper_dir);
    match kind {
        SpeechKind::Auto if whisper_in(&whisper_dir) => {
            speech_encoder(SpeechKind::WhisperTrim, Some(&whisper_dir), device)
        }
        SpeechKind::Auto | SpeechKind::Logmel => Ok((SpeechKind::Logmel, Box::new(LogMelEncoder))),
        SpeechKind::Whisper | SpeechKind::WhisperTrim => {
            let w = speech::whisper::load(&whisper_dir, device)
                .with_context(|| format!("loading Whisper from {}", whisper_dir.display()))?;
            // `whisper-trim` encodes the audio plus 1 s of Whisper's padding instead of the
            // whole 30 s window (see `speech::whisper::Window`): ~15× cheaper for 2 s clips.
            let w = if kind == SpeechKind::WhisperTrim {
                w.with_window(speech::whisper::Window::Trimmed {
                    context: speech::whisper::TRIM_CONTEXT,
                })
            } else {
                w
            };
            Ok((kind, Box::new(w)))
        }
        SpeechKind::Hubert | SpeechKind::Wav2vec2 => {
            let dir = weights.with_context(|| {
                format!("--speech {kind} needs --speech-weights DIR (a Hugging Face model folder)")
            })?;
            let m = speech::wav2vec2::load(dir, device)
                .with_context(|| format!("loading {kind} from {}", dir.display()))?;
            Ok((kind, Box::new(m)))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{SpeechKind, TextKind};

    /// The command-line name, `Display` and the `run.json` spelling are one name per kind, so
    /// runs written when the kinds were strings keep loading.
    #[test]
    fn kinds_read_and_write_their_run_json_names() {
        for &k in SpeechKind::ALL {
            assert_eq!(k.name().parse::<SpeechKind>(), Ok(k));
            assert_eq!(serde_json::to_value(k).unwrap(), k.name());
        }
        for &k in TextKind::ALL {
            assert_eq!(k.name().parse::<TextKind>(), Ok(k));
            assert_eq!(serde_json::to_value(k).unwrap(), k.name());
        }
        let old: SpeechKind = serde_json::from_str("\"whisper-trim\"").unwrap();
        assert_eq!(old, SpeechKind::WhisperTrim);
        let e = "mfcc".parse::<SpeechKind>().unwrap_err();
        assert!(
            e.contains("unknown speech encoder \"mfcc\"") && e.contains("wav2vec2"),
            "{e}"
        );
    }
}
