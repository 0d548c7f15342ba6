//! A run loaded once for many generations: the generator, both encoders and the FLAME model.
//! `generate` (the CLI) and the server both go through [`Service::generate`], so the same
//! audio, sentence, subject and seed give the same numbers on every path.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use burn::tensor::Device;
use speech::{Samples, SpeechEncoder};
use text::TextEncoder;
use vqvae2::{Generator, TextInput, TextKey};

use corpus::Emotion;
use flame::npy::NpyArray;

use crate::bail;
use crate::baselines::{Baseline, BaselineKind};
use crate::encoders::{feature_cache_dir, speech_encoder, text_encoder};
use crate::error::{Error, Result};
use crate::run::{RunConfig, identity_vector, load_generator};

/// Sentences longer than this are refused (a sentence about emotion, not a document).
pub const MAX_TEXT_CHARS: usize = 1000;
/// Keys of one request at most.
pub const MAX_KEYS: usize = 64;

/// One emotion sentence, optionally from a time on: `"A man feels calm.@0"`,
/// `"A man feels furious.@2.5"` (seconds).
#[derive(Debug, Clone, PartialEq)]
pub struct KeyedText {
    pub text: String,
    pub at_s: Option<f64>,
}

impl KeyedText {
    /// Every `--text` of a request, parsed and checked together ([`check_texts`]).
    pub fn parse_all(texts: &[String]) -> Result<Vec<Self>> {
        let texts = texts
            .iter()
            .map(|t| Self::parse(t))
            .collect::<Result<Vec<_>>>()?;
        check_texts(&texts)?;
        Ok(texts)
    }

    /// `TEXT` or `TEXT@SECONDS` (the last `@` followed by a number starts the time).
    pub fn parse(s: &str) -> Result<Self> {
        if let Some((text, t)) = s.rsplit_once('@')
            && let Ok(at) = t.trim().parse::<f64>()
        {
            if !at.is_finite() || at < 0.0 {
                bail!("text key {s:?}: the time must be a number of seconds ≥ 0");
            }
            return Ok(Self {
                text: text.trim().to_string(),
                at_s: Some(at),
            });
        }
        Ok(Self {
            text: s.trim().to_string(),
            at_s: None,
        })
    }
}

/// Checks a request's sentences: one plain sentence, or keys with increasing times.
pub fn check_texts(texts: &[KeyedText]) -> Result<()> {
    if texts.is_empty() {
        bail!("no emotion sentence: give one such as \"A woman feels furious.\"");
    }
    if texts.len() > MAX_KEYS {
        bail!("{} text keys: at most {MAX_KEYS}", texts.len());
    }
    for t in texts {
        if t.text.is_empty() {
            bail!("the emotion sentence is empty: give one such as \"A woman feels furious.\"");
        }
        if let Some(c) = t.text.chars().find(|c| c.is_control()) {
            bail!(
                "the emotion sentence {:?} holds the control character U+{:04X}: give plain text",
                t.text,
                c as u32
            );
        }
        if t.text.chars().count() > MAX_TEXT_CHARS {
            bail!(
                "an emotion sentence of {} characters: at most {MAX_TEXT_CHARS}",
                t.text.chars().count()
            );
        }
    }
    if texts.len() > 1 {
        if let Some(t) = texts.iter().find(|t| t.at_s.is_none()) {
            bail!(
                "{:?} has no time: with several sentences each needs one, as \"{}@2.5\"",
                t.text,
                t.text
            );
        }
        if let Some(w) = texts.windows(2).find(|w| w[1].at_s <= w[0].at_s) {
            bail!(
                "text key times must increase: {:?}@{} then {:?}@{}",
                w[0].text,
                w[0].at_s.unwrap_or(0.0),
                w[1].text,
                w[1].at_s.unwrap_or(0.0)
            );
        }
    }
    Ok(())
}

/// Refuses sentences keyed at or after the end of `frames` face frames of audio: such a key
/// would never apply. (One sentence applies throughout, whatever its time.)
pub fn check_key_times(texts: &[KeyedText], frames: usize) -> Result<()> {
    let end_s = frames as f64 / corpus::FPS as f64;
    if texts.len() > 1
        && let Some(t) = texts.iter().find(|t| t.at_s.is_some_and(|s| s >= end_s))
    {
        bail!(
            "text key {:?}@{} comes after the audio's end ({end_s:.2} s): it would never apply",
            t.text,
            t.at_s.unwrap_or(0.0)
        );
    }
    Ok(())
}

/// Refuses generated face parameters that are not all finite (a checkpoint holding NaN
/// weights gave all-NaN outputs and exit 0), naming the run: nothing non-finite is written.
pub fn check_finite(params: &[f32], run: &Path) -> Result<()> {
    let bad = params.iter().filter(|x| !x.is_finite()).count();
    if bad > 0 {
        bail!(
            "the model of {} produced {bad} non-finite values (NaN or infinite) among {} face \
             parameters: its checkpoints may be corrupt (retrain it, or check with `eval`); \
             nothing was written",
            run.display(),
            params.len()
        );
    }
    Ok(())
}

/// The text condition of a request, owned.
#[derive(Debug, Clone)]
pub enum Condition {
    Clip(Vec<f32>),
    Keys(Vec<TextKey>),
}

impl Condition {
    pub fn input(&self) -> TextInput<'_> {
        match self {
            Condition::Clip(t) => TextInput::Clip(t),
            Condition::Keys(k) => TextInput::Keys(k),
        }
    }
}

/// How offline generation cuts long audio (`--window` and `--overlap` of `generate` and
/// `serve`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Windowing {
    /// Window and overlap in frames for long audio (window: a multiple of 16, at least 32;
    /// overlap: at most half the window).
    pub window: usize,
    pub overlap: usize,
}

impl Default for Windowing {
    /// vqvae2's default window and overlap.
    fn default() -> Self {
        Self {
            window: vqvae2::generator::DEFAULT_WINDOW,
            overlap: vqvae2::generator::DEFAULT_OVERLAP,
        }
    }
}

/// A run ready to generate. Cloning shares the model and the encoders.
#[derive(Clone)]
pub struct Service {
    pub run: PathBuf,
    pub cfg: RunConfig,
    pub device: Device,
    pub generator: Generator,
    pub speech_name: crate::encoders::SpeechKind,
    speech: Arc<dyn SpeechEncoder>,
    pub text_name: crate::encoders::TextKind,
    /// `None` once released ([`Service::release_text_encoder`]).
    text: Option<Arc<dyn TextEncoder>>,
}

impl Service {
    /// Loads the run's generator (with the given windowing) and encoders.
    pub fn load(run: &Path, windowing: Windowing) -> Result<Self> {
        let Windowing { window, overlap } = windowing;
        let cfg = RunConfig::read(&run.join("run.json"))?;
        let device = cfg.backend.device().map_err(Error::msg)?;
        let generator = load_generator(run, &cfg, &device)?
            .with_window(window, overlap)
            .map_err(|e| Error::msg(format!("--window/--overlap: {e}")))?;
        let (speech_name, speech) =
            speech_encoder(cfg.speech, cfg.speech_weights.as_deref(), &device)?;
        let (text_name, text) = text_encoder(cfg.text, cfg.text_weights.as_deref(), &device)?;
        Ok(Self {
            run: run.to_path_buf(),
            cfg,
            device,
            generator,
            speech_name,
            speech: Arc::from(speech),
            text_name,
            text: Some(Arc::from(text)),
        })
    }

    /// The same run and encoders (shared, not loaded again) with another windowing, e.g. the
    /// server's streaming one.
    pub fn windowed(&self, window: usize, overlap: usize) -> Result<Self> {
        let generator = self
            .generator
            .clone()
            .with_window(window, overlap)
            .map_err(|e| Error::msg(format!("window/overlap: {e}")))?;
        Ok(Self {
            generator,
            ..self.clone()
        })
    }

    pub fn speech_encoder(&self) -> &dyn SpeechEncoder {
        self.speech.as_ref()
    }

    /// Face frames of `samples` of 16 kHz audio.
    pub fn frames_of(samples: usize) -> usize {
        speech::align::face_frames(samples, speech::SPEECH_RATE, corpus::FPS)
    }

    /// Speech features `(frames, dim)` of 16 kHz audio; through the feature cache of
    /// `train`/`eval` when `cached` (what `cli generate` does), computed alike otherwise.
    pub fn features(&self, audio: Samples<'_>, frames: usize, cached: bool) -> Result<Vec<f32>> {
        let feats = if cached {
            speech::FeatureCache::new(feature_cache_dir()).get_samples(
                self.speech.as_ref(),
                audio,
                frames,
            )?
        } else {
            self.speech.encode_samples(audio, frames)?
        };
        Ok(feats.data)
    }

    /// Frees the text encoder (MiniLM: 91 MB) once the sentences are encoded, for a caller
    /// that generates one request (`cli generate` on an hour of audio); [`Service::condition`]
    /// then refuses.
    pub fn release_text_encoder(&mut self) {
        self.text = None;
    }

    /// The sentences' condition: one embedding, or keys at their frames (25 fps).
    pub fn condition(&self, texts: &[KeyedText]) -> Result<Condition> {
        check_texts(texts)?;
        let sentences: Vec<&str> = texts.iter().map(|t| t.text.as_str()).collect();
        let text = self.text.as_ref().ok_or_else(|| {
            Error::msg("the text encoder was released after this service's sentences were encoded")
        })?;
        let emb = vqvae2::host(text.encode(&sentences, &self.device)?);
        let d = emb.len() / sentences.len();
        if texts.len() == 1 {
            return Ok(Condition::Clip(emb));
        }
        Ok(Condition::Keys(
            texts
                .iter()
                .zip(emb.chunks_exact(d))
                .map(|(t, e)| TextKey {
                    frame: t.at_s.unwrap_or(0.0) * corpus::FPS as f64,
                    embedding: e.to_vec(),
                })
                .collect(),
        ))
    }

    /// A subject's identity vector; `Err` for an id the run was not trained on when `strict`.
    pub fn identity(&self, subject: Option<&str>, strict: bool) -> Result<Vec<f32>> {
        if let Some(s) = subject
            && !self.cfg.subjects.iter().any(|k| k == s)
        {
            if strict {
                bail!(
                    "unknown subject {s:?}: the run knows {}",
                    self.cfg.subjects.join(", ")
                );
            }
            eprintln!(
                "subject {s:?} was not in training ({}): using the zero identity",
                self.cfg.subjects.join(", ")
            );
        }
        Ok(identity_vector(&self.cfg, subject))
    }

    /// Speech features → `samples` sequences of `(frames, 103)`.
    pub fn generate_features(
        &self,
        feats: &[f32],
        frames: usize,
        identity: &[f32],
        condition: &Condition,
        samples: usize,
        seed: u64,
    ) -> Result<Vec<Vec<f32>>> {
        Ok(self.generator.generate(
            &vqvae2::Request {
                speech: feats,
                frames,
                identity,
                text: condition.input(),
            },
            samples,
            seed,
            &self.device,
        )?)
    }

    /// Checks that the audio gives at least one face frame.
    pub fn check_audio(samples: usize, name: &str) -> Result<usize> {
        let frames = Self::frames_of(samples);
        if frames == 0 {
            bail!("{name}: shorter than one face frame (40 ms)");
        }
        Ok(frames)
    }
}

/// Writes `samples` (each `frames` rows) to `path` as `generate` writes `params.npy`:
/// `(T, D)` for one sample, `(S, T, D)` for more (`D`: 103 FLAME parameters, or a baseline's
/// own width). `eval --save-samples` writes through it too.
pub fn write_params(path: &Path, samples: &[Vec<f32>], frames: usize) -> Result<()> {
    let width = samples.first().map_or(0, |s| s.len() / frames.max(1));
    let shape = match samples.len() {
        1 => vec![frames, width],
        n => vec![n, frames, width],
    };
    NpyArray::from_f32(shape, samples.concat()).write(path)?;
    Ok(())
}

/// The model that makes the face: vqface's generator, or a Table 1 baseline trained beside
/// the run with the emotion it is given (if it takes one).
pub enum Source<'a> {
    Vqface,
    Baseline {
        model: &'a Baseline,
        emotion: Option<(Emotion, u8)>,
    },
}

impl<'a> Source<'a> {
    /// `model` with the emotion `label` names (`NAME` or `NAME:LEVEL`), else the emotion words
    /// of the request's sentence, for `samples` samples; refused for a sentence keyed over
    /// time, and for more than one sample of a deterministic model.
    pub fn baseline(
        model: &'a Baseline,
        label: Option<&str>,
        texts: &[KeyedText],
        samples: usize,
    ) -> Result<Self> {
        model.kind.check_samples(samples)?;
        let emotion = crate::baselines::generation_emotion(model.kind, label, texts)?;
        Ok(Source::Baseline { model, emotion })
    }

    /// What `generate` prints about the model's conditioning.
    pub fn describe(&self) -> String {
        match self {
            Source::Vqface => "vqface".into(),
            Source::Baseline { model, emotion } => {
                let label = crate::baselines::label(model.kind, model.space);
                match emotion {
                    Some((e, level)) => {
                        format!("{label}: emotion {} at intensity {level}", e.name())
                    }
                    None => format!("{label}: no emotion input, the sentence is not used"),
                }
            }
        }
    }
}

/// One generation's inputs: 16 kHz mono speech and what conditions the face.
#[derive(Debug, Clone, Copy)]
pub struct Request<'a> {
    /// In memory, or spooled to a file (`cli generate`: an hour is 230 MB).
    pub audio: Samples<'a>,
    /// The audio's name in error messages (its file, or "the audio").
    pub audio_name: &'a str,
    pub texts: &'a [KeyedText],
    /// A training subject id (its identity one-hot).
    pub subject: Option<&'a str>,
    /// Sample `k` is drawn with seed `seed + k`.
    pub samples: usize,
    pub seed: u64,
    /// Speech features through the feature cache of `train`/`eval` (`cli generate`, Python)
    /// or computed afresh (the server: uploads are not worth caching).
    pub cached: bool,
    /// An unknown subject is refused (the server) or warned about and given the zero
    /// identity (`cli generate`).
    pub strict_subject: bool,
}

/// A request checked against the run, before the expensive work: what a caller refuses as
/// the user's mistake (bad key times, an unknown subject, a sentence the encoder refuses).
pub struct Checked<'a> {
    request: Request<'a>,
    pub frames: usize,
    identity: Vec<f32>,
    condition: Condition,
}

/// A checked request encoded: its speech features and what conditions the face, owned.
pub struct Encoded {
    feats: Vec<f32>,
    pub frames: usize,
    identity: Vec<f32>,
    condition: Condition,
    samples: usize,
    seed: u64,
}

/// What one generation gave: `samples` sequences of `(frames, 103)` FLAME parameters.
#[derive(Debug, Clone)]
pub struct Generation {
    pub frames: usize,
    pub samples: Vec<Vec<f32>>,
    /// Seconds spent in the generator (speech and text encoders excluded).
    pub generation_s: f64,
}

impl Service {
    /// Checks `r` against the run: frames, key times, subject, sentences.
    pub fn check<'a>(&self, r: Request<'a>) -> Result<Checked<'a>> {
        if !(1..=crate::generate::MAX_SAMPLES).contains(&r.samples) {
            bail!(
                "samples={}: 1 to {}",
                r.samples,
                crate::generate::MAX_SAMPLES
            );
        }
        let frames = Self::check_audio(r.audio.len(), r.audio_name)?;
        check_key_times(r.texts, frames)?;
        let identity = self.identity(r.subject, r.strict_subject)?;
        let condition = self.condition(r.texts)?;
        Ok(Checked {
            request: r,
            frames,
            identity,
            condition,
        })
    }

    /// Generates a checked request with `source`: the one path of `cli generate`, the server
    /// and the Python package. Non-finite outputs are refused, naming the run.
    pub fn generate(&self, c: &Checked<'_>, source: &Source<'_>) -> Result<Generation> {
        self.generate_encoded(&self.encode(c)?, source)
    }

    /// A checked request's speech features, with what the generation needs besides (the
    /// audio is then no longer needed).
    pub fn encode(&self, c: &Checked<'_>) -> Result<Encoded> {
        let r = &c.request;
        Ok(Encoded {
            feats: self.features(r.audio, c.frames, r.cached)?,
            frames: c.frames,
            identity: c.identity.clone(),
            condition: c.condition.clone(),
            samples: r.samples,
            seed: r.seed,
        })
    }

    /// [`Service::generate`] from the features [`Service::encode`] computed.
    pub fn generate_encoded(&self, e: &Encoded, source: &Source<'_>) -> Result<Generation> {
        let started = std::time::Instant::now();
        let samples = match source {
            Source::Vqface => self.generate_features(
                &e.feats,
                e.frames,
                &e.identity,
                &e.condition,
                e.samples,
                e.seed,
            )?,
            Source::Baseline { model, emotion } => {
                let cond = crate::baselines::condition(model.kind, e.identity.clone(), *emotion);
                model.generate(&e.feats, e.frames, &cond, e.samples, e.seed)?
            }
        };
        let generation_s = started.elapsed().as_secs_f64();
        for p in &samples {
            check_finite(p, &self.run)?;
        }
        Ok(Generation {
            frames: e.frames,
            samples,
            generation_s,
        })
    }

    /// Baseline `kind` trained beside the run, loaded for generation (FLAME parameters);
    /// `samples` is checked first (a deterministic model gives one).
    pub fn baseline(&self, kind: BaselineKind, samples: usize) -> Result<Baseline> {
        kind.check_samples(samples)?;
        crate::baselines::for_generation(&self.run, kind, self.generator.speech_dim(), &self.device)
    }
}
