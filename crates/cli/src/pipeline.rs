//! What `train`, `eval` and `generate` share: the run's resolved configuration, the encoders
//! it names, and the corpus turned into stage-1 / stage-2 batches.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use corpus::batch::{FaceBatch, Span, eval_spans, random_crop};
use corpus::{Corpus, FRAME_DIM, Identity, Split, SplitKind, TextGenerator};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use speech::{FeatureCache, LogMelEncoder, SpeechEncoder};
use text::TextEncoder;
use vqvae2::stage2::Stage2Batch;
use vqvae2::train::{Stage1Data, TrainConfig};
use vqvae2::train2::Stage2Data;
use vqvae2::{Batch, Generator, Stage1Config, Stage2Config};

/// Everything a run was made with; written as `run.json` (the `--config` format).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    pub corpus: PathBuf,
    /// Copied from the corpus index: numbers measured on a synthetic corpus are labelled so.
    #[serde(default)]
    pub synthetic: bool,
    pub preset: String,
    pub split: SplitKind,
    pub split_seed: u64,
    /// Use only the first N clips (sorted by name); for tests and smoke runs.
    #[serde(default)]
    pub max_clips: Option<usize>,
    pub speech: String,
    #[serde(default)]
    pub speech_weights: Option<PathBuf>,
    pub text: String,
    #[serde(default)]
    pub text_weights: Option<PathBuf>,
    pub text_seed: u64,
    /// Sentences drawn per clip for training (1: one fixed sentence; more: each training item
    /// takes one of them at random, as the reference draws a fresh sentence per epoch).
    #[serde(default = "one")]
    pub text_variants: usize,
    pub backend: String,
    /// Training crop length in frames.
    pub window: usize,
    /// Training subjects (identity one-hot order).
    #[serde(default)]
    pub subjects: Vec<String>,
    pub stage1: Stage1Config,
    pub stage2: Stage2Config,
    pub train1: TrainConfig,
    pub train2: TrainConfig,
}

impl RunConfig {
    pub fn read(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let is_toml = path.extension().and_then(|e| e.to_str()) == Some("toml");
        if is_toml {
            toml::from_str(&text)
                .with_context(|| format!("{}: not a run configuration", path.display()))
        } else {
            serde_json::from_str(&text)
                .with_context(|| format!("{}: not a run configuration", path.display()))
        }
    }
}

fn one() -> usize {
    1
}

/// Training recipes per preset: (stage-1 epochs, stage-2 epochs, batch, warmup).
pub fn train_configs(preset: &str) -> Result<(TrainConfig, TrainConfig)> {
    let (e1, e2, batch, warmup) = match preset {
        "paper" => (800, 200, 64, 5000),
        // Stage 2's validation loss is flat after ~20 epochs (main job, 2026-12-16: 2.6126e-2
        // at 20, 2.6043e-2 at 40), so the main job spends its 12 minutes on stage 1.
        "quick" => (60, 20, 16, 200),
        "tiny" => (1, 1, 4, 10),
        other => bail!("unknown preset {other:?}: paper, quick or tiny"),
    };
    // `paper` is the reference recipe exactly. `quick` starts its codebooks by k-means on
    // the encoder's outputs (its EMA codebooks restart dead codes every step) and uses a
    // lower learning-rate factor (0.3: the Noam peak at d = 128 and warmup 200 is then
    // 1.9e-3; with 1.0 the codebooks collapse within two epochs, see README "Codebook
    // learning"); `tiny` resets dead codes per epoch.
    let t1 = TrainConfig {
        epochs: e1,
        batch_size: batch,
        warmup,
        log_every: 1,
        code_reset: preset == "tiny",
        kmeans_init: preset == "quick",
        lr_init: if preset == "quick" { 0.3 } else { 1.0 },
        ..TrainConfig::default()
    };
    let t2 = TrainConfig {
        epochs: e2,
        batch_size: if preset == "paper" { 16 } else { batch },
        lr_init: if preset == "paper" { 0.1 } else { 0.5 },
        warmup: if preset == "paper" { 10_000 } else { warmup },
        log_every: 1,
        ..TrainConfig::default()
    };
    Ok((t1, t2))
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
        .unwrap_or_else(crate::text_cmd::default_minilm_dir);
    match name {
        "auto" if minilm_dir.join("config.json").exists() => {
            text_encoder("minilm", Some(&minilm_dir), device)
        }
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

pub fn default_whisper_dir() -> PathBuf {
    std::env::var_os("VQFACE_WHISPER_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(std::env::var_os("HOME").unwrap_or_else(|| "/root".into()))
                .join(".cache/vqface/whisper-tiny.en")
        })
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
        "auto"
            if whisper_dir.join("model.bin").is_file()
                || whisper_dir.join("config.json").is_file() =>
        {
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

pub fn feature_cache_dir() -> PathBuf {
    std::env::var_os("VQFACE_CACHE_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(std::env::var_os("HOME").unwrap_or_else(|| "/root".into()))
                .join(".cache/vqface/features")
        })
}

/// The corpus in memory, ready for batching.
pub struct Prepared {
    pub corpus: Corpus,
    /// Indices into `corpus.clips()` that are used (all, or the first `max_clips`).
    pub split: Split,
    pub identity: Identity,
    pub faces: Vec<Vec<f32>>,
    pub shapes: Vec<Vec<f32>>,
    pub frames: Vec<usize>,
    pub sentences: Vec<String>,
    /// Every drawn sentence's embedding per clip; the first is the clip's evaluation sentence.
    pub text_variants: Vec<Vec<Vec<f32>>>,
    pub speech: Vec<Vec<f32>>,
    pub speech_dim: usize,
    pub text_dim: usize,
    pub window: usize,
}

impl Prepared {
    /// Loads faces, encodes text (cached) and speech (cached) for every clip used.
    pub fn load(
        cfg: &RunConfig,
        run_dir: &Path,
        device: &Device,
        with_speech: bool,
        quiet: bool,
    ) -> Result<Self> {
        let corpus = Corpus::open(&cfg.corpus)
            .with_context(|| format!("opening corpus {}", cfg.corpus.display()))?;
        let mut clips: Vec<usize> = (0..corpus.clips().len()).collect();
        if let Some(n) = cfg.max_clips {
            // A balanced subset: every k-th clip in name order.
            let step = (clips.len() / n.max(1)).max(1);
            clips = clips.into_iter().step_by(step).take(n).collect();
        }
        let metas: Vec<corpus::ClipMeta> =
            clips.iter().map(|&i| corpus.clips()[i].clone()).collect();
        let split = Split::new(cfg.split, &metas, &corpus.index, cfg.split_seed)
            .map_err(|e| anyhow::anyhow!("{}: {e}", cfg.corpus.display()))?;
        if split.train.is_empty() {
            bail!(
                "{}: the {:?} split has no training clips",
                cfg.corpus.display(),
                cfg.split
            );
        }
        let identity = if cfg.subjects.is_empty() {
            Identity::from_clips(split.train.iter().map(|&i| &metas[i]))
        } else {
            Identity {
                subjects: cfg.subjects.clone(),
            }
        };
        let bar = crate::progress(metas.len(), "loading clips", quiet);
        let mut faces = Vec::new();
        let mut shapes = Vec::new();
        for m in &metas {
            let (f, s) = corpus.load_face(m)?;
            faces.push(f);
            shapes.push(s);
            bar.inc(1);
        }
        bar.finish_and_clear();
        let frames: Vec<usize> = metas.iter().map(|m| m.frames).collect();
        // Variant 0 is the clip's sentence for validation, evaluation and the fixed setting.
        let variants = cfg.text_variants.max(1);
        let text_gen = TextGenerator::new(cfg.text_seed, variants > 1);
        let all_sentences: Vec<String> = metas
            .iter()
            .flat_map(|m| {
                (0..variants as u64)
                    .map(|v| text_gen.for_clip(&m.name, m.gender, m.emotion, m.intensity, v))
                    .collect::<Vec<_>>()
            })
            .collect();
        let (_, enc) = text_encoder(&cfg.text, cfg.text_weights.as_deref(), device)?;
        let cache_path = run_dir.join("text_cache.json");
        let mut cache = text::EmbeddingCache::open(&cache_path, enc.as_ref())?;
        let refs: Vec<&str> = all_sentences.iter().map(String::as_str).collect();
        let embedded = cache.get(enc.as_ref(), &refs, device)?;
        let text_variants: Vec<Vec<Vec<f32>>> =
            embedded.chunks(variants).map(|c| c.to_vec()).collect();
        let sentences: Vec<String> = all_sentences.iter().step_by(variants).cloned().collect();
        std::fs::create_dir_all(run_dir).ok();
        cache.save(&cache_path)?;
        let text_dim = enc.dim();
        let (_, speech_enc) = speech_encoder(&cfg.speech, cfg.speech_weights.as_deref(), device)?;
        let speech_dim = speech_enc.dim();
        let mut speech = Vec::new();
        if with_speech {
            use rayon::prelude::*;
            let fc = FeatureCache::new(feature_cache_dir());
            let bar = crate::progress(metas.len(), "speech features", quiet);
            // Clips in parallel: the encoders run mostly on one core each.
            speech = metas
                .par_iter()
                .map(|m| -> Result<Vec<f32>> {
                    let path = corpus.audio_path(m);
                    let audio = speech::audio::load(&path, corpus::SAMPLE_RATE)?;
                    // The corpus format stores exactly 640 samples per face frame; speech
                    // that does not match its faces would train on misaligned lips.
                    let want = m.frames * corpus::SAMPLES_PER_FRAME;
                    if audio.samples.len().abs_diff(want) >= corpus::SAMPLES_PER_FRAME {
                        bail!(
                            "{}: {:.3} s of audio for {} face frames ({:.3} s); the corpus format \
                             needs exactly {} samples per frame (run `corpus stats` on the corpus, \
                             and prepare the clip again)",
                            path.display(),
                            audio.samples.len() as f64 / corpus::SAMPLE_RATE as f64,
                            m.frames,
                            m.frames as f64 / corpus::FPS as f64,
                            corpus::SAMPLES_PER_FRAME
                        );
                    }
                    let f = fc.get(speech_enc.as_ref(), &audio.samples, m.frames)?;
                    bar.inc(1);
                    Ok(f.data)
                })
                .collect::<Result<Vec<_>>>()?;
            bar.finish_and_clear();
        }
        // Re-index the corpus view to the used clips.
        let mut corpus = corpus;
        corpus.index.clips = metas;
        Ok(Self {
            corpus,
            split,
            identity,
            faces,
            shapes,
            frames,
            sentences,
            text_variants,
            speech,
            speech_dim,
            text_dim,
            window: cfg.window,
        })
    }

    /// Identity one-hots and text embeddings; `variants[i]` picks item i's sentence.
    fn conditions(
        &self,
        spans: &[Span],
        variants: Option<&[usize]>,
        device: &Device,
    ) -> (Tensor<2>, Tensor<2>) {
        let n = self.identity.len().max(1);
        let mut ids = Vec::with_capacity(spans.len() * n);
        let mut tx = Vec::with_capacity(spans.len() * self.text_dim);
        for (i, s) in spans.iter().enumerate() {
            let mut oh = self.identity.one_hot(&self.corpus.clips()[s.clip].subject);
            oh.resize(n, 0.0);
            ids.extend(oh);
            let v = variants.map_or(0, |v| v[i]);
            tx.extend_from_slice(&self.text_variants[s.clip][v]);
        }
        (
            Tensor::from_data(TensorData::new(ids, [spans.len(), n]), device),
            Tensor::from_data(TensorData::new(tx, [spans.len(), self.text_dim]), device),
        )
    }

    pub fn stage1_batch(&self, spans: &[Span], device: &Device) -> Batch {
        self.stage1_batch_with(spans, None, device)
    }

    fn stage1_batch_with(
        &self,
        spans: &[Span],
        variants: Option<&[usize]>,
        device: &Device,
    ) -> Batch {
        let fb = FaceBatch::assemble(spans, |c| &self.faces[c]);
        let (identity, text) = self.conditions(spans, variants, device);
        Batch {
            face: Tensor::from_data(
                TensorData::new(fb.face, [spans.len(), fb.t_padded, FRAME_DIM]),
                device,
            ),
            lengths: fb.lengths,
            identity,
            text,
        }
    }

    pub fn stage2_batch(&self, spans: &[Span], device: &Device) -> Stage2Batch {
        self.stage2_batch_with(spans, None, device)
    }

    fn stage2_batch_with(
        &self,
        spans: &[Span],
        variants: Option<&[usize]>,
        device: &Device,
    ) -> Stage2Batch {
        let b1 = self.stage1_batch_with(spans, variants, device);
        let tp = b1.face.dims()[1];
        let d = self.speech_dim;
        let mut sp = vec![0.0f32; spans.len() * tp * d];
        for (b, s) in spans.iter().enumerate() {
            let src = &self.speech[s.clip][s.start * d..(s.start + s.len) * d];
            sp[b * tp * d..][..src.len()].copy_from_slice(src);
        }
        Stage2Batch {
            speech: Tensor::from_data(TensorData::new(sp, [spans.len(), tp, d]), device),
            stage1: b1,
        }
    }

    /// Training windows and, per item, which of its sentences it takes (all from `rng`, so a
    /// resumed run draws the same).
    fn train_spans(&self, items: &[usize], rng: &mut ChaCha8Rng) -> (Vec<Span>, Vec<usize>) {
        use rand::Rng;
        items
            .iter()
            .map(|&i| {
                let c = self.split.train[i];
                let span = random_crop(c, self.frames[c], self.window, rng);
                let n = self.text_variants[c].len();
                (span, if n > 1 { rng.gen_range(0..n) } else { 0 })
            })
            .unzip()
    }

    pub fn eval_spans(&self, clips: &[usize], batch: usize) -> Vec<Vec<Span>> {
        let list: Vec<(usize, usize)> = clips.iter().map(|&c| (c, self.frames[c])).collect();
        eval_spans(&list, batch)
    }

    /// Per-dimension mean and standard deviation of the training frames.
    pub fn face_mean_std(&self) -> (Vec<f32>, Vec<f32>) {
        let mean = self.mean_face();
        let mut sq = vec![0.0f64; FRAME_DIM];
        let mut n = 0usize;
        for &c in &self.split.train {
            for row in self.faces[c].chunks_exact(FRAME_DIM) {
                for ((s, v), m) in sq.iter_mut().zip(row).zip(&mean) {
                    *s += ((v - m) as f64).powi(2);
                }
                n += 1;
            }
        }
        let std = sq
            .iter()
            .map(|s| (s / n.max(1) as f64).sqrt() as f32)
            .collect();
        (mean, std)
    }

    /// Mean training face parameters (the "mean face" reference row).
    pub fn mean_face(&self) -> Vec<f32> {
        let mut sum = vec![0.0f64; FRAME_DIM];
        let mut n = 0usize;
        for &c in &self.split.train {
            for row in self.faces[c].chunks_exact(FRAME_DIM) {
                for (s, v) in sum.iter_mut().zip(row) {
                    *s += *v as f64;
                }
                n += 1;
            }
        }
        sum.iter().map(|s| (s / n.max(1) as f64) as f32).collect()
    }
}

impl Stage1Data for Prepared {
    fn train_len(&self) -> usize {
        self.split.train.len()
    }
    fn train_batch(&self, items: &[usize], rng: &mut ChaCha8Rng, device: &Device) -> Batch {
        let (spans, variants) = self.train_spans(items, rng);
        self.stage1_batch_with(&spans, Some(&variants), device)
    }
    fn val_batches(&self, device: &Device) -> Vec<Batch> {
        self.eval_spans(&self.split.val, 16)
            .iter()
            .map(|s| self.stage1_batch(s, device))
            .collect()
    }
    fn face_stats(&self) -> Option<(Vec<f32>, Vec<f32>)> {
        Some(self.face_mean_std())
    }
}

impl Stage2Data for Prepared {
    fn train_len(&self) -> usize {
        self.split.train.len()
    }
    fn train_batch(&self, items: &[usize], rng: &mut ChaCha8Rng, device: &Device) -> Stage2Batch {
        let (spans, variants) = self.train_spans(items, rng);
        self.stage2_batch_with(&spans, Some(&variants), device)
    }
    fn val_batches(&self, device: &Device) -> Vec<Stage2Batch> {
        self.eval_spans(&self.split.val, 16)
            .iter()
            .map(|s| self.stage2_batch(s, device))
            .collect()
    }
}

/// The newest run under `runs/` (by its run.json's modification time).
pub fn newest_run(root: &Path) -> Result<PathBuf> {
    let mut best: Option<(std::time::SystemTime, PathBuf)> = None;
    let entries = std::fs::read_dir(root).with_context(|| {
        format!(
            "{}: no runs yet; train one with `cargo run --release -p cli -- train`",
            root.display()
        )
    })?;
    for e in entries.flatten() {
        let p = e.path().join("run.json");
        if let Ok(t) = p.metadata().and_then(|m| m.modified())
            && best.as_ref().is_none_or(|(bt, _)| t > *bt)
        {
            best = Some((t, e.path()));
        }
    }
    best.map(|b| b.1)
        .with_context(|| format!("{}: no run directory with a run.json", root.display()))
}

/// The checkpoint to use in a stage directory: best on validation, else the last.
pub fn checkpoint(stage_dir: &Path) -> Result<PathBuf> {
    for name in ["best.bpk", "last.bpk"] {
        let p = stage_dir.join(name);
        if p.exists() {
            return Ok(p);
        }
    }
    bail!(
        "{}: no checkpoint (best.bpk or last.bpk); has this stage been trained?",
        stage_dir.display()
    )
}

/// The run's generator: both stages from their checkpoints (best on validation, else last).
pub fn load_generator(run: &Path, cfg: &RunConfig, device: &Device) -> Result<Generator> {
    let stage1 =
        vqvae2::train::load_checkpoint(&checkpoint(&run.join("stage1"))?, &cfg.stage1, device)?
            .valid();
    let stage2 = vqvae2::train2::load_stage2(
        &checkpoint(&run.join("stage2"))?,
        &cfg.stage1,
        &cfg.stage2,
        device,
    )?
    .valid();
    Ok(Generator::new(stage1, stage2, &cfg.stage1, &cfg.stage2))
}

/// The identity vector the run's model takes for `subject`: its training one-hot, or zeros
/// for a subject it was not trained on (or none).
pub fn identity_vector(cfg: &RunConfig, subject: Option<&str>) -> Vec<f32> {
    let identity = Identity {
        subjects: cfg.subjects.clone(),
    };
    let mut v = subject
        .map(|s| identity.one_hot(s))
        .unwrap_or_else(|| vec![0.0; identity.len()]);
    v.resize(cfg.stage1.n_ids, 0.0);
    v
}

/// The seed of a test clip's samples in `eval`; `generate --seed` with it writes the same
/// samples.
pub fn clip_seed(eval_seed: u64, clip_name: &str) -> u64 {
    eval_seed ^ corpus::text::fnv1a(clip_name.as_bytes())
}
