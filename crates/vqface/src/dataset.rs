//! The dataset: a corpus in memory with its text and speech features, turned into stage-1 and
//! stage-2 batches.

use std::path::Path;

use burn::tensor::{Device, Tensor, TensorData};
use corpus::batch::{Augment, FaceBatch, Span, eval_spans, resample};
use corpus::degrade::Degrade;
use corpus::pauses::{Pauses, pad_face};
use corpus::{Corpus, FRAME_DIM, Identity, Split, TextGenerator};
use rand_chacha::ChaCha8Rng;
use speech::FeatureCache;
use vqvae2::Batch;
use vqvae2::stage2::Stage2Batch;
use vqvae2::train::{Stage1Data, Stage2Data};

use crate::bail;
use crate::encoders::{feature_cache_dir, speech_encoder, text_encoder};
use crate::error::{Context, Result};
use crate::run::RunConfig;

/// The clips' sentences and their embeddings (through the run's text cache).
struct Texts {
    /// Each clip's evaluation sentence (variant 0).
    sentences: Vec<String>,
    /// Every drawn sentence's embedding per clip.
    variants: Vec<Vec<Vec<f32>>>,
    dim: usize,
}

impl Texts {
    fn encode(
        cfg: &RunConfig,
        metas: &[corpus::ClipMeta],
        run_dir: &Path,
        device: &Device,
    ) -> Result<Self> {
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
        let (_, enc) = text_encoder(cfg.text, cfg.text_weights.as_deref(), device)?;
        let cache_path = run_dir.join("text_cache.json");
        let mut cache = text::EmbeddingCache::open(&cache_path, enc.as_ref())?;
        let refs: Vec<&str> = all_sentences.iter().map(String::as_str).collect();
        let embedded = cache.get(enc.as_ref(), &refs, device)?;
        std::fs::create_dir_all(run_dir).ok();
        cache.save(&cache_path)?;
        Ok(Self {
            sentences: all_sentences.iter().step_by(variants).cloned().collect(),
            variants: embedded.chunks(variants).map(|c| c.to_vec()).collect(),
            dim: enc.dim(),
        })
    }
}

/// Speech features of every clip (through the feature cache), clips in parallel: the encoders
/// run mostly on one core each. Audio that does not match its clip's face frames is refused.
fn speech_features(
    corpus: &Corpus,
    metas: &[corpus::ClipMeta],
    enc: &dyn speech::SpeechEncoder,
    quiet: bool,
) -> Result<Vec<Vec<f32>>> {
    use rayon::prelude::*;
    let fc = FeatureCache::new(feature_cache_dir());
    let bar = vqvae2::progress::counter(metas.len(), "speech features", quiet);
    let speech = metas
        .par_iter()
        .map(|m| -> Result<Vec<f32>> {
            let path = corpus.audio_path(m);
            let audio = speech::audio::load(&path, corpus::SAMPLE_RATE)?;
            // The corpus format stores exactly 640 samples per face frame; speech that does
            // not match its faces would train on misaligned lips.
            let want = m.frames * corpus::SAMPLES_PER_FRAME;
            if audio.samples.len().abs_diff(want) >= corpus::SAMPLES_PER_FRAME {
                bail!(
                    "{}: {:.3} s of audio for {} face frames ({:.3} s); the corpus format needs \
                     exactly {} samples per frame (run `corpus stats` on the corpus, and \
                     prepare the clip again)",
                    path.display(),
                    audio.samples.len() as f64 / corpus::SAMPLE_RATE as f64,
                    m.frames,
                    m.frames as f64 / corpus::FPS as f64,
                    corpus::SAMPLES_PER_FRAME
                );
            }
            let f = fc.get(enc, &audio.samples, m.frames)?;
            bar.inc(1);
            Ok(f.data)
        })
        .collect::<Result<Vec<_>>>()?;
    bar.finish_and_clear();
    Ok(speech)
}

/// A training clip's copy with pauses around its speech: frames added before and after, and
/// the speech features of the whole copy.
#[derive(Debug, Clone)]
pub struct Paused {
    pub lead: usize,
    pub trail: usize,
    pub speech: Vec<f32>,
}

/// Clip `m`'s audio at the corpus rate, whole frames long, as the corpus stores it (checked
/// when the clip's own features were computed): what its training copies are made from.
fn clip_samples(corpus: &Corpus, m: &corpus::ClipMeta) -> Result<Vec<f32>> {
    let audio = speech::audio::load(&corpus.audio_path(m), corpus::SAMPLE_RATE)?;
    let mut samples = audio.samples;
    samples.resize(m.frames * corpus::SAMPLES_PER_FRAME, 0.0);
    Ok(samples)
}

/// The paused copies of the training clips `train`, their features through the cache, clips
/// in parallel.
fn paused_copies(
    corpus: &Corpus,
    train: &[usize],
    pauses: &Pauses,
    enc: &dyn speech::SpeechEncoder,
    quiet: bool,
) -> Result<Vec<(usize, Paused)>> {
    use rayon::prelude::*;
    let fc = FeatureCache::new(feature_cache_dir());
    let bar = vqvae2::progress::counter(train.len(), "speech features of paused copies", quiet);
    let out = train
        .par_iter()
        .map(|&c| -> Result<(usize, Paused)> {
            let m = &corpus.clips()[c];
            let samples = clip_samples(corpus, m)?;
            let copy = pauses.pad(&m.name, &samples);
            let frames = copy.lead + m.frames + copy.trail;
            let f = fc.get(enc, &copy.audio, frames)?;
            bar.inc(1);
            Ok((
                c,
                Paused {
                    lead: copy.lead,
                    trail: copy.trail,
                    speech: f.data,
                },
            ))
        })
        .collect::<Result<Vec<_>>>()?;
    bar.finish_and_clear();
    Ok(out)
}

/// The degraded copies of the training clips `train` (`corpus::degrade`), their features
/// through the cache, clips in parallel.
fn degraded_copies(
    corpus: &Corpus,
    train: &[usize],
    degrade: &Degrade,
    enc: &dyn speech::SpeechEncoder,
    quiet: bool,
) -> Result<Vec<(usize, Vec<Vec<f32>>)>> {
    use rayon::prelude::*;
    let fc = FeatureCache::new(feature_cache_dir());
    let what = "speech features of degraded copies";
    let bar = vqvae2::progress::counter(train.len() * degrade.copies, what, quiet);
    let out = train
        .par_iter()
        .map(|&c| -> Result<(usize, Vec<Vec<f32>>)> {
            let m = &corpus.clips()[c];
            let samples = clip_samples(corpus, m)?;
            let mut copies = Vec::with_capacity(degrade.copies);
            for k in 0..degrade.copies {
                let (_, copy) = degrade.copy(&m.name, k, &samples);
                copies.push(fc.get(enc, &copy, m.frames)?.data);
                bar.inc(1);
            }
            Ok((c, copies))
        })
        .collect::<Result<Vec<_>>>()?;
    bar.finish_and_clear();
    Ok(out)
}

/// One drawn training item.
struct Drawn<'a> {
    clip: usize,
    positions: Vec<f32>,
    variant: usize,
    paused: Option<&'a Paused>,
    /// The speech features of the degraded copy it takes, if it takes one.
    degraded: Option<&'a [f32]>,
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
    /// Training augmentation of stage 1 and stage 2.
    pub augment: [Augment; 2],
    /// Stage 2's paused copies ([`Prepared::add_pauses`]): per clip, none or its copy.
    pub paused: Vec<Option<Paused>>,
    pub pauses: Pauses,
    /// Stage 2's degraded copies ([`Prepared::add_degraded`]): per clip, its copies' features
    /// (none when off).
    pub degraded: Vec<Vec<Vec<f32>>>,
    pub degrade: Degrade,
    /// The lip-vertex metric of the corpus's FLAME model, for stage 1's lip term (set by the
    /// caller that knows the model: `None` after [`Prepared::load`]).
    pub lip_metric: Option<Vec<f32>>,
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
        cfg.validate()
            .map_err(|e| crate::Error::msg(format!("run configuration: {e}")))?;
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
            .map_err(|e| crate::Error::msg(format!("{}: {e}", cfg.corpus.display())))?;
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
        let bar = vqvae2::progress::counter(metas.len(), "loading clips", quiet);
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
        let texts = Texts::encode(cfg, &metas, run_dir, device)?;
        let (_, speech_enc) = speech_encoder(cfg.speech, cfg.speech_weights.as_deref(), device)?;
        let speech_dim = speech_enc.dim();
        let speech = if with_speech {
            speech_features(&corpus, &metas, speech_enc.as_ref(), quiet)?
        } else {
            Vec::new()
        };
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
            sentences: texts.sentences,
            text_variants: texts.variants,
            speech,
            speech_dim,
            text_dim: texts.dim,
            window: cfg.window,
            augment: [cfg.augment1, cfg.augment2],
            paused: Vec::new(),
            pauses: Pauses::default(),
            degraded: Vec::new(),
            degrade: Degrade::default(),
            lip_metric: None,
        })
    }

    /// Stage 2's paused copies of the training clips, as `cfg.pauses` says (nothing when off):
    /// computed once (the features are cached), drawn per item by [`Stage2Data::train_batch`].
    pub fn add_pauses(&mut self, cfg: &RunConfig, device: &Device, quiet: bool) -> Result<()> {
        self.pauses = cfg.pauses;
        self.paused = vec![None; self.frames.len()];
        if cfg.pauses.is_off() {
            return Ok(());
        }
        let (_, enc) = speech_encoder(cfg.speech, cfg.speech_weights.as_deref(), device)?;
        for (c, p) in paused_copies(
            &self.corpus,
            &self.split.train,
            &cfg.pauses,
            enc.as_ref(),
            quiet,
        )? {
            self.paused[c] = Some(p);
        }
        Ok(())
    }

    /// Stage 2's degraded copies of the training clips, as `cfg.degrade` says (nothing when
    /// off): `cfg.degrade.copies` per clip, their features cached.
    pub fn add_degraded(&mut self, cfg: &RunConfig, device: &Device, quiet: bool) -> Result<()> {
        self.degrade = cfg.degrade;
        self.degraded = vec![Vec::new(); self.frames.len()];
        if cfg.degrade.is_off() {
            return Ok(());
        }
        let (_, enc) = speech_encoder(cfg.speech, cfg.speech_weights.as_deref(), device)?;
        let train = &self.split.train;
        for (c, copies) in degraded_copies(&self.corpus, train, &cfg.degrade, enc.as_ref(), quiet)?
        {
            self.degraded[c] = copies;
        }
        Ok(())
    }

    /// Identity one-hots and text embeddings of `clips`; `variants[i]` picks item i's sentence.
    fn conditions(
        &self,
        clips: &[usize],
        variants: Option<&[usize]>,
        device: &Device,
    ) -> (Tensor<2>, Tensor<2>) {
        let n = self.identity.len().max(1);
        let mut ids = Vec::with_capacity(clips.len() * n);
        let mut tx = Vec::with_capacity(clips.len() * self.text_dim);
        for (i, &c) in clips.iter().enumerate() {
            let mut oh = self.identity.one_hot(&self.corpus.clips()[c].subject);
            oh.resize(n, 0.0);
            ids.extend(oh);
            let v = variants.map_or(0, |v| v[i]);
            tx.extend_from_slice(&self.text_variants[c][v]);
        }
        (
            Tensor::from_data(TensorData::new(ids, [clips.len(), n]), device),
            Tensor::from_data(TensorData::new(tx, [clips.len(), self.text_dim]), device),
        )
    }

    /// Whole spans with each clip's evaluation sentence.
    pub fn stage1_batch(&self, spans: &[Span], device: &Device) -> Batch {
        let fb = FaceBatch::assemble(spans, |c| &self.faces[c]);
        let clips: Vec<usize> = spans.iter().map(|s| s.clip).collect();
        self.face_batch(fb, &clips, None, device)
    }

    fn face_batch(
        &self,
        fb: FaceBatch,
        clips: &[usize],
        variants: Option<&[usize]>,
        device: &Device,
    ) -> Batch {
        let (identity, text) = self.conditions(clips, variants, device);
        Batch {
            face: Tensor::from_data(
                TensorData::new(fb.face, [clips.len(), fb.t_padded, FRAME_DIM]),
                device,
            ),
            lengths: fb.lengths,
            identity,
            text,
        }
    }

    pub fn stage2_batch(&self, spans: &[Span], device: &Device) -> Stage2Batch {
        let b1 = self.stage1_batch(spans, device);
        let speech: Vec<&[f32]> = spans
            .iter()
            .map(|s| &self.speech[s.clip][s.start * self.speech_dim..][..s.len * self.speech_dim])
            .collect();
        self.with_speech(b1, &speech, device)
    }

    /// `b1` with its items' speech features `(len, speech_dim)` padded to its length.
    fn with_speech(&self, b1: Batch, speech: &[&[f32]], device: &Device) -> Stage2Batch {
        let tp = b1.face.dims()[1];
        let d = self.speech_dim;
        let mut sp = vec![0.0f32; speech.len() * tp * d];
        for (b, src) in speech.iter().enumerate() {
            sp[b * tp * d..][..src.len()].copy_from_slice(src);
        }
        Stage2Batch {
            speech: Tensor::from_data(TensorData::new(sp, [speech.len(), tp, d]), device),
            stage1: b1,
        }
    }

    /// Training items: per item its clip, the source frame positions of its (augmented)
    /// window, which of its sentences it takes, and whether it is the clip's paused copy (for
    /// stage 2 only, `with_speech`); all from `rng`, so a resumed run draws the same. Nothing
    /// is drawn for pauses when they are off, so older runs draw as before.
    fn train_items(
        &self,
        items: &[usize],
        augment: &Augment,
        with_speech: bool,
        rng: &mut ChaCha8Rng,
    ) -> Vec<Drawn<'_>> {
        use rand::Rng;
        items
            .iter()
            .map(|&i| {
                let c = self.split.train[i];
                let paused = match self.paused.get(c) {
                    Some(Some(p))
                        if with_speech
                            && !self.pauses.is_off()
                            && rng.gen_range(0.0..1.0) < self.pauses.share =>
                    {
                        Some(p)
                    }
                    _ => None,
                };
                let degraded = match self.degraded.get(c) {
                    Some(copies)
                        if with_speech
                            && paused.is_none()
                            && !copies.is_empty()
                            && rng.gen_range(0.0..1.0) < self.degrade.share =>
                    {
                        Some(copies[rng.gen_range(0..copies.len())].as_slice())
                    }
                    _ => None,
                };
                let frames = self.frames[c] + paused.map_or(0, |p| p.lead + p.trail);
                let positions = augment.positions(frames, self.window, rng);
                let n = self.text_variants[c].len();
                let variant = if n > 1 { rng.gen_range(0..n) } else { 0 };
                Drawn {
                    clip: c,
                    positions,
                    variant,
                    paused,
                    degraded,
                }
            })
            .collect()
    }

    /// A stage-1 training batch and, for stage 2, the matching speech features.
    fn train_batch_with(
        &self,
        items: &[usize],
        augment: &Augment,
        with_speech: bool,
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> (Batch, Vec<Vec<f32>>) {
        let drawn = self.train_items(items, augment, with_speech, rng);
        let faces: Vec<Vec<f32>> = drawn
            .iter()
            .map(|d| match d.paused {
                Some(p) => {
                    let face = pad_face(&self.faces[d.clip], p.lead, p.trail);
                    resample(&face, FRAME_DIM, &d.positions)
                }
                None => resample(&self.faces[d.clip], FRAME_DIM, &d.positions),
            })
            .collect();
        let speech: Vec<Vec<f32>> = if with_speech {
            drawn
                .iter()
                .map(|d| {
                    let src = match (d.paused, d.degraded) {
                        (Some(p), _) => &p.speech,
                        (None, Some(copy)) => copy,
                        (None, None) => &self.speech[d.clip],
                    };
                    resample(src, self.speech_dim, &d.positions)
                })
                .collect()
        } else {
            Vec::new()
        };
        let spans: Vec<Span> = drawn
            .iter()
            .enumerate()
            .map(|(i, d)| Span {
                clip: i,
                start: 0,
                len: d.positions.len(),
            })
            .collect();
        let fb = FaceBatch::assemble(&spans, |i| &faces[i]);
        let clips: Vec<usize> = drawn.iter().map(|d| d.clip).collect();
        let variants: Vec<usize> = drawn.iter().map(|d| d.variant).collect();
        (self.face_batch(fb, &clips, Some(&variants), device), speech)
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
        self.train_batch_with(items, &self.augment[0], false, rng, device)
            .0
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
    fn lip_metric(&self) -> Option<Vec<f32>> {
        self.lip_metric.clone()
    }
}

impl Stage2Data for Prepared {
    fn train_len(&self) -> usize {
        self.split.train.len()
    }
    fn train_batch(&self, items: &[usize], rng: &mut ChaCha8Rng, device: &Device) -> Stage2Batch {
        let (b1, speech) = self.train_batch_with(items, &self.augment[1], true, rng, device);
        let refs: Vec<&[f32]> = speech.iter().map(Vec::as_slice).collect();
        self.with_speech(b1, &refs, device)
    }
    fn val_batches(&self, device: &Device) -> Vec<Stage2Batch> {
        self.eval_spans(&self.split.val, 16)
            .iter()
            .map(|s| self.stage2_batch(s, device))
            .collect()
    }
}
