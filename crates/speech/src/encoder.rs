//! Speech encoders behind one interface, and the per-clip feature cache.

use std::path::{Path, PathBuf};

use ::audio::Samples;

use crate::align;
use crate::logmel;

/// Features `(frames, dim)` row-major at `fps` frames per second.
#[derive(Clone, Debug, PartialEq)]
pub struct Features {
    pub data: Vec<f32>,
    pub frames: usize,
    pub dim: usize,
    pub fps: f64,
}

impl Features {
    /// The first item of a `(B, T, D)` tensor.
    pub fn from_tensor(h: burn::tensor::Tensor<3>, fps: f64) -> Self {
        let [_, t, d] = h.dims();
        let mut data = h
            .into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .expect("f32 features");
        data.truncate(t * d);
        Features {
            data,
            frames: t,
            dim: d,
            fps,
        }
    }

    /// Linearly interpolated to exactly `t` frames (the face frame count).
    pub fn to_frames(&self, t: usize) -> Features {
        Features {
            data: align::interpolate(&self.data, self.frames, self.dim, t),
            frames: t,
            dim: self.dim,
            fps: if self.frames == 0 {
                self.fps
            } else {
                self.fps * t as f64 / self.frames as f64
            },
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum EncoderError {
    #[error("{path}: {reason}")]
    Weights { path: PathBuf, reason: String },
    #[error("{0}")]
    Input(String),
    #[error(transparent)]
    Audio(#[from] ::audio::AudioError),
}

/// Turns a store's load report into an error naming the weights file when tensors are missing
/// or do not fit ([`formats::weights::misfit`]).
pub fn check_loaded(path: &Path, result: &burn::store::ApplyResult) -> Result<(), EncoderError> {
    match formats::weights::misfit(result.applied.len(), &result.errors, &result.missing) {
        None => Ok(()),
        Some(reason) => Err(EncoderError::Weights {
            path: path.to_path_buf(),
            reason,
        }),
    }
}

/// A frozen speech feature extractor over 16 kHz mono audio in [−1, 1].
pub trait SpeechEncoder: Send + Sync {
    /// Identity for caches: encoder kind and weights (a digest), never a path alone.
    fn id(&self) -> String;
    fn dim(&self) -> usize;
    /// Last hidden state at the encoder's own frame rate.
    fn encode(&self, audio: &[f32]) -> Result<Features, EncoderError>;
    /// [`Self::encode`] interpolated to exactly `frames` frames (the face's); an encoder may
    /// do it without holding the whole audio's features at its own rate, with the same values.
    fn encode_frames(&self, audio: &[f32], frames: usize) -> Result<Features, EncoderError> {
        Ok(self.encode(audio)?.to_frames(frames))
    }
    /// [`Self::encode_frames`] of samples in memory or spooled to a file: an encoder may read
    /// them window by window (Whisper does) instead of holding them whole; same values.
    fn encode_samples(&self, audio: Samples<'_>, frames: usize) -> Result<Features, EncoderError> {
        match audio {
            Samples::Memory(a) => self.encode_frames(a, frames),
            spooled => self.encode_frames(&spooled.to_vec()?, frames),
        }
    }
}

/// Log-mel without pretrained weights: Whisper's 80-bin log-mel at 100 Hz, four frames
/// stacked per 40 ms, i.e. `(T, 320)` at 25 fps. The trainable convolutions that follow are
/// stage 2's own input layers.
#[derive(Clone, Copy, Debug, Default)]
pub struct LogMelEncoder;

pub const LOGMEL_STACK: usize = 4;

impl SpeechEncoder for LogMelEncoder {
    fn id(&self) -> String {
        "logmel-80x4".into()
    }

    fn dim(&self) -> usize {
        logmel::N_MELS * LOGMEL_STACK
    }

    fn encode(&self, audio: &[f32]) -> Result<Features, EncoderError> {
        let (mel, frames) = logmel::log_mel(audio);
        let t = frames / LOGMEL_STACK;
        let dim = self.dim();
        let mut data = mel;
        data.truncate(t * dim);
        Ok(Features {
            data,
            frames: t,
            dim,
            fps: logmel::RATE as f64 / (logmel::HOP * LOGMEL_STACK) as f64,
        })
    }
}

/// Features of each clip computed once: `DIR/{encoder}/{audio digest}.f32` (a tiny header,
/// then little-endian f32), keyed by the audio's content and the encoder's identity.
#[derive(Clone, Debug)]
pub struct FeatureCache {
    pub dir: PathBuf,
}

const MAGIC: &[u8; 8] = b"VQFEAT01";

impl FeatureCache {
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    fn path(
        &self,
        encoder: &str,
        audio: Samples<'_>,
        frames: usize,
    ) -> Result<PathBuf, EncoderError> {
        let mut hash = formats::Fnv1a::default();
        audio.for_each_chunk(|chunk| {
            for v in chunk {
                hash.update(&v.to_le_bytes());
            }
        })?;
        let h = hash.finish();
        let safe: String = encoder
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        Ok(self
            .dir
            .join(safe)
            .join(format!("{h:016x}-{}-{frames}.f32", audio.len())))
    }

    /// Cached features for `audio` aligned to `frames` face frames, computing them on a miss.
    pub fn get(
        &self,
        encoder: &dyn SpeechEncoder,
        audio: &[f32],
        frames: usize,
    ) -> Result<Features, EncoderError> {
        self.get_samples(encoder, Samples::Memory(audio), frames)
    }

    /// [`Self::get`] of samples in memory or spooled to a file (the same cache entry).
    pub fn get_samples(
        &self,
        encoder: &dyn SpeechEncoder,
        audio: Samples<'_>,
        frames: usize,
    ) -> Result<Features, EncoderError> {
        let path = self.path(&encoder.id(), audio, frames)?;
        if let Some(f) = read(&path)
            && f.frames == frames
            && f.dim == encoder.dim()
        {
            return Ok(f);
        }
        let feats = encoder.encode_samples(audio, frames)?;
        write(&path, &feats).map_err(|e| EncoderError::Weights {
            path: path.clone(),
            reason: format!("cannot write feature cache: {e}"),
        })?;
        Ok(feats)
    }
}

// The cache files are read and written through a buffer (64 KiB at a time), so an hour of
// features (138 MB) is never held twice.
fn read(path: &Path) -> Option<Features> {
    use std::io::Read;
    let file = std::fs::File::open(path).ok()?;
    let len = file.metadata().ok()?.len();
    let mut r = std::io::BufReader::new(file);
    let mut head = [0u8; 32];
    r.read_exact(&mut head).ok()?;
    if &head[..8] != MAGIC {
        return None;
    }
    let u = |i: usize| u64::from_le_bytes(head[i..i + 8].try_into().expect("8 bytes"));
    let (frames, dim) = (u(8) as usize, u(16) as usize);
    let fps = f64::from_le_bytes(head[24..32].try_into().expect("8 bytes"));
    // Checked: a damaged header's counts can multiply past `usize::MAX` and wrap to the
    // body's length.
    let n = frames.checked_mul(dim)?;
    if n.checked_mul(4).map(|b| b as u64) != len.checked_sub(32) {
        return None;
    }
    let mut data = Vec::with_capacity(n);
    let mut chunk = vec![0u8; 1 << 16];
    while data.len() < n {
        let bytes = &mut chunk[..((n - data.len()) * 4).min(1 << 16)];
        r.read_exact(bytes).ok()?;
        data.extend(
            bytes
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))),
        );
    }
    Some(Features {
        data,
        frames,
        dim,
        fps,
    })
}

fn write(path: &Path, f: &Features) -> std::io::Result<()> {
    use std::io::Write;
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d)?;
    }
    formats::write_atomic_with(path, |w| {
        w.write_all(MAGIC)?;
        w.write_all(&(f.frames as u64).to_le_bytes())?;
        w.write_all(&(f.dim as u64).to_le_bytes())?;
        w.write_all(&f.fps.to_le_bytes())?;
        for v in &f.data {
            w.write_all(&v.to_le_bytes())?;
        }
        Ok(())
    })
}

/// Refuses a configuration whose parameters could not fit in its weights file (at least one
/// byte per parameter: int8 is the smallest storage any loader here reads). Checked before
/// any tensor is allocated, so a corrupt or hostile `config.json` / `model.bin` header is an
/// error naming the file instead of an attempt to allocate terabytes.
pub fn check_size(path: &Path, params: u128, weights: &Path) -> Result<(), EncoderError> {
    // A missing weights file is reported where it is opened, by its name.
    let Ok(meta) = std::fs::metadata(weights) else {
        return Ok(());
    };
    let bytes = meta.len() as u128;
    if params > bytes.max(1) {
        return Err(EncoderError::Weights {
            path: path.to_path_buf(),
            reason: format!(
                "the configuration describes {params} parameters, more than the {bytes} bytes of {} can hold",
                weights.display()
            ),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logmel_encoder_gives_25_fps_and_the_cache_returns_the_same_features() {
        let audio: Vec<f32> = (0..16_000).map(|i| (i as f32 * 0.3).sin() * 0.2).collect();
        let f = LogMelEncoder.encode(&audio).unwrap();
        assert_eq!((f.frames, f.dim), (25, 320));
        assert!((f.fps - 25.0).abs() < 1e-9);
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let cache = FeatureCache::new(dir);
        let a = cache.get(&LogMelEncoder, &audio, 25).unwrap();
        let files = std::fs::read_dir(dir.join("logmel-80x4")).unwrap().count();
        assert_eq!(files, 1);
        let b = cache.get(&LogMelEncoder, &audio, 25).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.data, f.data);
        // Other audio, other entry.
        cache.get(&LogMelEncoder, &audio[..8000], 12).unwrap();
        assert_eq!(
            std::fs::read_dir(dir.join("logmel-80x4")).unwrap().count(),
            2
        );
    }

    /// Features larger than the reader's 64 KiB buffer (and not a multiple of it) read back
    /// exactly as written.
    #[test]
    fn a_cache_file_of_many_chunks_reads_back_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("entry.f32");
        let f = Features {
            data: (0..40_003 * 3)
                .map(|i| (i as f32 * 0.731).sin() * 1e3)
                .collect(),
            frames: 40_003,
            dim: 3,
            fps: 25.0,
        };
        write(&path, &f).unwrap();
        assert_eq!(read(&path), Some(f));
    }

    /// A cache file whose frame count times its width wraps to its body's length (2^62
    /// frames of 4 values, no body) read as 2^62 frames with no values.
    #[test]
    fn a_cache_header_whose_counts_overflow_is_not_read() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("entry.bin");
        let mut bytes = MAGIC.to_vec();
        bytes.extend((1u64 << 62).to_le_bytes());
        bytes.extend(4u64.to_le_bytes());
        bytes.extend(25f64.to_le_bytes());
        std::fs::write(&path, &bytes).unwrap();
        assert!(read(&path).is_none());
        // The same header with its real body length reads.
        let mut good = MAGIC.to_vec();
        good.extend(2u64.to_le_bytes());
        good.extend(4u64.to_le_bytes());
        good.extend(25f64.to_le_bytes());
        good.extend([0u8; 32]);
        std::fs::write(&path, &good).unwrap();
        assert_eq!(read(&path).map(|f| (f.frames, f.dim)), Some((2, 4)));
    }
}
