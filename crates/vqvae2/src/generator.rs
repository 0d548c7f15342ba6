//! The one generator: speech features, identity and a text embedding → N sampled `(T, 103)`
//! face-parameter sequences. `eval`, `generate` and every later consumer call this, so what is
//! measured is what users run.
//!
//! - Any length: windows of `window` frames overlapping by `overlap`, linearly cross-faded.
//! - Sample `k` draws its codes from its own stream, seeded with `seed + k`
//!   ([`Generator::sample_seed`]), so a sample is the same whether it runs alone or in a batch
//!   and whether 1 or 100 samples are asked for.
//! - Samples run as one batch per window (up to [`MAX_BATCH`] at a time), each cut to exactly
//!   T frames.

use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::blocks::Text;
use crate::config::{Stage1Config, flame_dims};
use crate::stage1::Stage1;
use crate::stage2::{Codes, Stage2, Stage2Config};

/// Default window and overlap in frames (10.24 s and 1.28 s at 25 fps).
pub const DEFAULT_WINDOW: usize = 256;
pub const DEFAULT_OVERLAP: usize = 32;
/// Samples run together in one forward pass at most (bounds memory for large `samples`).
pub const MAX_BATCH: usize = 16;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GenerateError {
    #[error("window {window}, overlap {overlap}: {reason}")]
    Window {
        window: usize,
        overlap: usize,
        reason: &'static str,
    },
    #[error("{what}: {reason}")]
    Input { what: &'static str, reason: String },
}

fn input(what: &'static str, reason: String) -> GenerateError {
    GenerateError::Input { what, reason }
}

/// What to generate from: speech features `(frames, speech_dim)` row-major on the host, the
/// identity vector `(n_ids,)` and the text condition (one embedding `(text_dim,)`, or keys).
#[derive(Debug, Clone, Copy)]
pub struct Request<'a> {
    pub speech: &'a [f32],
    pub frames: usize,
    pub identity: &'a [f32],
    pub text: TextInput<'a>,
}

/// A trained model ready to generate: the frozen stage 1 and stage 2, both in evaluation mode.
/// Cloning shares the parameters' storage (burn tensors are reference-counted).
#[derive(Clone)]
pub struct Generator {
    pub stage1: Stage1,
    pub stage2: Stage2,
    /// Sampling temperature on plain code distances (SPEC.md §4: 0.2).
    pub tau: f64,
    window: usize,
    overlap: usize,
    speech_dim: usize,
    n_ids: usize,
    text_dim: usize,
}

impl Generator {
    /// Wraps trained models (call `.valid()` on them first) with the default windowing.
    pub fn new(
        stage1: Stage1,
        stage2: Stage2,
        stage1_config: &Stage1Config,
        stage2_config: &Stage2Config,
    ) -> Self {
        Self {
            stage1,
            stage2,
            tau: stage2_config.tau,
            window: DEFAULT_WINDOW,
            overlap: DEFAULT_OVERLAP,
            speech_dim: stage2_config.speech_dim,
            n_ids: stage1_config.n_ids,
            text_dim: stage1_config.text_dim,
        }
    }

    /// Sets the windowing for long audio: `window` a multiple of 16 of at least 32 frames,
    /// `overlap` at most half of it.
    pub fn with_window(mut self, window: usize, overlap: usize) -> Result<Self, GenerateError> {
        let bad = |reason| {
            Err(GenerateError::Window {
                window,
                overlap,
                reason,
            })
        };
        if window < 32 || !window.is_multiple_of(16) {
            return bad("the window must be a multiple of 16 frames, at least 32");
        }
        if overlap > window / 2 {
            return bad("the overlap must be at most half the window");
        }
        self.window = window;
        self.overlap = overlap;
        Ok(self)
    }

    pub fn window(&self) -> (usize, usize) {
        (self.window, self.overlap)
    }

    pub fn speech_dim(&self) -> usize {
        self.speech_dim
    }

    pub fn n_ids(&self) -> usize {
        self.n_ids
    }

    pub fn text_dim(&self) -> usize {
        self.text_dim
    }

    /// The seed of sample `k` of a request seeded with `seed`.
    pub fn sample_seed(seed: u64, k: usize) -> u64 {
        seed.wrapping_add(k as u64)
    }

    /// A request → `samples` sequences of exactly `(T, 103)`; sample `k` is drawn with
    /// [`Generator::sample_seed`]`(seed, k)`.
    pub fn generate(
        &self,
        request: &Request,
        samples: usize,
        seed: u64,
        device: &Device,
    ) -> Result<Vec<Vec<f32>>, GenerateError> {
        self.check(request, samples)?;
        crate::in_pool(|| {
            let mut out = Vec::with_capacity(samples);
            for first in (0..samples).step_by(MAX_BATCH) {
                let n = MAX_BATCH.min(samples - first);
                out.extend(self.generate_batch(request, first..first + n, seed, device)?);
            }
            Ok(out)
        })
    }

    /// Plain distances from stage 2's latents to every code, per level, over the valid
    /// positions of the request's first window, times the lookup's
    /// [`crate::Quantizer::distance_scale`] (what τ divides): `(level, K, (positions × K))`.
    /// What τ sampling draws from; `eval` reports the nearest/second-nearest gap.
    #[allow(clippy::type_complexity)]
    pub fn code_distances(
        &self,
        request: &Request,
        device: &Device,
    ) -> Result<Vec<(&'static str, usize, Vec<f32>)>, GenerateError> {
        self.check(request, 1)?;
        let len = request.frames.min(self.window);
        let dim = self.speech_dim;
        let x = Tensor::<3>::from_data(
            TensorData::new(request.speech[..len * dim].to_vec(), [1, len, dim]),
            device,
        );
        let id = Tensor::<2>::from_data(
            TensorData::new(request.identity.to_vec(), [1, request.identity.len()]),
            device,
        );
        let text = match request.text {
            TextInput::Clip(t) => StreamText::Clip(t.to_vec()),
            TextInput::Keys(k) => StreamText::Keys(k.to_vec()),
        };
        let tx = self.text_tensor(&text, 1, 0, crate::Stage1::padded_len(len), device);
        let out =
            self.stage2
                .forward::<ChaCha8Rng>(&self.stage1, x, &[len], &id, &tx, Codes::ArgMin);
        let mut levels = Vec::new();
        let mut level =
            |name: &'static str, z: Tensor<3>, q: &crate::quantizer::Quantizer, per: usize| {
                let [_, t, d] = z.dims();
                let n = len.div_ceil(per).min(t);
                let flat = z.reshape([t, d]).slice([0..n, 0..d]);
                let scale = q.distance_scale() as f32;
                let dist: Vec<f32> = q
                    .squared_distances(flat)
                    .into_data()
                    .convert::<f32>()
                    .try_into_vec::<f32>()
                    .unwrap_or_default()
                    .into_iter()
                    .map(|x| scale * x.max(0.0).sqrt())
                    .collect();
                levels.push((name, q.codes(), dist));
            };
        if let (Some(z), Some(q)) = (out.z_top, &self.stage1.quantizers.top) {
            level("top", z, q, 16);
        }
        level("bottom", out.z_bottom, &self.stage1.quantizers.bottom, 8);
        Ok(levels)
    }

    fn check(&self, request: &Request, samples: usize) -> Result<(), GenerateError> {
        let Request {
            speech,
            frames,
            identity,
            text,
        } = *request;
        if frames == 0 {
            return Err(input("speech", "no frames".into()));
        }
        if speech.len() != frames * self.speech_dim {
            return Err(input(
                "speech",
                format!(
                    "{} values is not ({frames}, {}) features",
                    speech.len(),
                    self.speech_dim
                ),
            ));
        }
        if let Some(i) = speech.iter().position(|x| !x.is_finite()) {
            return Err(input("speech", format!("non-finite feature at {i}")));
        }
        self.check_conditions(identity, &text)?;
        if samples == 0 {
            return Err(input("samples", "at least one sample is needed".into()));
        }
        Ok(())
    }

    fn check_conditions(&self, identity: &[f32], text: &TextInput) -> Result<(), GenerateError> {
        if identity.len() != self.n_ids {
            return Err(input(
                "identity",
                format!(
                    "{} values, the model has {} ids",
                    identity.len(),
                    self.n_ids
                ),
            ));
        }
        let embeddings: Vec<&[f32]> = match text {
            TextInput::Clip(t) => vec![t],
            TextInput::Keys(keys) => {
                if keys.is_empty() {
                    return Err(input("text keys", "no key".into()));
                }
                if let Some(k) = keys.iter().find(|k| !k.frame.is_finite()) {
                    return Err(input(
                        "text keys",
                        format!("time {} is not finite", k.frame),
                    ));
                }
                if let Some(w) = keys.windows(2).find(|w| w[1].frame <= w[0].frame) {
                    return Err(input(
                        "text keys",
                        format!(
                            "key times must increase (frame {} then {})",
                            w[0].frame, w[1].frame
                        ),
                    ));
                }
                keys.iter().map(|k| k.embedding.as_slice()).collect()
            }
        };
        for t in embeddings {
            if t.len() != self.text_dim {
                return Err(input(
                    "text embedding",
                    format!("{} values, the model takes {}", t.len(), self.text_dim),
                ));
            }
            if t.iter().any(|x| !x.is_finite()) {
                return Err(input("conditions", "non-finite value".into()));
            }
        }
        if identity.iter().any(|x| !x.is_finite()) {
            return Err(input("conditions", "non-finite value".into()));
        }
        Ok(())
    }

    /// The samples `ks` in one batch per window: the stream path fed everything at once, so
    /// streamed and offline generation are one computation.
    fn generate_batch(
        &self,
        request: &Request,
        ks: std::ops::Range<usize>,
        seed: u64,
        device: &Device,
    ) -> Result<Vec<Vec<f32>>, GenerateError> {
        let mut stream = self.stream(request.identity, request.text, ks, seed)?;
        let mut out = stream.push(self, request.speech, 0, true, device)?;
        for o in &mut out {
            debug_assert_eq!(o.len(), request.frames * flame_dims::FRAME);
            o.truncate(request.frames * flame_dims::FRAME);
        }
        Ok(out)
    }

    /// Starts incremental generation of samples `ks` (seeded as [`Generator::generate`]):
    /// feed speech features with [`Stream::push`] as they arrive; frames come back as soon as
    /// no later window can change them. With the same features the frames are bit-identical
    /// to [`Generator::generate`]'s.
    pub fn stream(
        &self,
        identity: &[f32],
        text: TextInput,
        ks: std::ops::Range<usize>,
        seed: u64,
    ) -> Result<Stream, GenerateError> {
        if ks.is_empty() {
            return Err(input("samples", "at least one sample is needed".into()));
        }
        self.check_conditions(identity, &text)?;
        Ok(Stream {
            rngs: ks
                .map(|k| ChaCha8Rng::seed_from_u64(Self::sample_seed(seed, k)))
                .collect(),
            identity: identity.to_vec(),
            text: match text {
                TextInput::Clip(t) => StreamText::Clip(t.to_vec()),
                TextInput::Keys(k) => StreamText::Keys(k.to_vec()),
            },
            acc: Vec::new(),
            weight: Vec::new(),
            base: 0,
            next_start: 0,
            finished: false,
        })
    }

    /// The text condition of `n` items for frames `start..start + tp`.
    fn text_tensor(
        &self,
        text: &StreamText,
        n: usize,
        start: usize,
        tp: usize,
        device: &Device,
    ) -> Text {
        let d = self.text_dim;
        match text {
            StreamText::Clip(t) => Text::Clip(Tensor::<2>::from_data(
                TensorData::new(t.iter().copied().cycle().take(d * n).collect(), [n, d]),
                device,
            )),
            StreamText::Keys(keys) => {
                let mut one = Vec::with_capacity(tp * d);
                for f in start..start + tp {
                    one.extend(interpolate_keys(keys, f as f64));
                }
                let all: Vec<f32> = one.iter().copied().cycle().take(one.len() * n).collect();
                Text::Frames(Tensor::<3>::from_data(
                    TensorData::new(all, [n, tp, d]),
                    device,
                ))
            }
        }
    }

    /// One window of frames `frames` (its speech `chunk`) of `n` items → `(n × len × 103)`
    /// row-major faces.
    fn window_faces(
        &self,
        chunk: &[f32],
        frames: std::ops::Range<usize>,
        identity: &[f32],
        text: &StreamText,
        rngs: &mut [ChaCha8Rng],
        device: &Device,
    ) -> Vec<f32> {
        let (start, len) = (frames.start, frames.len());
        let n = rngs.len();
        let dim = self.speech_dim;
        let repeat =
            |row: &[f32]| -> Vec<f32> { row.iter().copied().cycle().take(row.len() * n).collect() };
        let id = Tensor::<2>::from_data(
            TensorData::new(repeat(identity), [n, identity.len()]),
            device,
        );
        let tx = self.text_tensor(text, n, start, Stage1::padded_len(len), device);
        let x = Tensor::<3>::from_data(TensorData::new(repeat(chunk), [n, len, dim]), device);
        self.stage2
            .forward(
                &self.stage1,
                x,
                &vec![len; n],
                &id,
                &tx,
                Codes::Sample {
                    tau: self.tau,
                    rngs,
                },
            )
            .face
            .into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .expect("f32 faces")
    }
}

/// One sentence's embedding from a time on: keyed emotion (`generate --text "…@2.5"`).
#[derive(Debug, Clone, PartialEq)]
pub struct TextKey {
    /// Face frame (25 fps) at which the conditioning equals this embedding.
    pub frame: f64,
    pub embedding: Vec<f32>,
}

/// The text condition of a request.
#[derive(Debug, Clone, Copy)]
pub enum TextInput<'a> {
    /// One embedding `(text_dim,)` for the whole clip (the paper).
    Clip(&'a [f32]),
    /// Keys sorted by frame: the embedding is linearly interpolated between neighbouring keys
    /// (held before the first and after the last), frame by frame; each level of the model
    /// sees the mean over its frames.
    Keys(&'a [TextKey]),
}

/// The embedding at `frame` of keys sorted by frame.
pub fn interpolate_keys(keys: &[TextKey], frame: f64) -> Vec<f32> {
    let Some(first) = keys.first() else {
        return Vec::new();
    };
    if frame <= first.frame {
        return first.embedding.clone();
    }
    for w in keys.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        if frame < b.frame {
            let u = ((frame - a.frame) / (b.frame - a.frame).max(1e-9)) as f32;
            return a
                .embedding
                .iter()
                .zip(&b.embedding)
                .map(|(x, y)| x + u * (y - x))
                .collect();
        }
    }
    keys[keys.len() - 1].embedding.clone()
}

#[derive(Debug, Clone)]
enum StreamText {
    Clip(Vec<f32>),
    Keys(Vec<TextKey>),
}

/// Incremental generation ([`Generator::stream`]): the windowed, cross-faded generator run
/// window by window as speech features arrive.
#[derive(Debug, Clone)]
pub struct Stream {
    rngs: Vec<ChaCha8Rng>,
    identity: Vec<f32>,
    text: StreamText,
    /// Per sample, the weighted sums of frames `base..`; `weight` their weights.
    acc: Vec<Vec<f32>>,
    weight: Vec<f32>,
    /// The first frame not yet returned.
    base: usize,
    next_start: usize,
    finished: bool,
}

impl Stream {
    /// The first frame whose features the next window needs: `push` may drop earlier ones.
    pub fn next_needed(&self) -> usize {
        self.next_start
    }

    /// Frames returned so far.
    pub fn emitted(&self) -> usize {
        self.base
    }

    pub fn is_finished(&self) -> bool {
        self.finished
    }

    /// Frames of look-ahead the stream needs beyond a frame before that frame is final, at
    /// most: a window's first frame waits for the whole window (plus one frame to know it is
    /// not the last).
    pub fn max_lookahead(generator: &Generator) -> usize {
        generator.window + 1
    }

    /// Speech features of frames `offset..offset + speech.len() / dim` (all frames known so
    /// far; `offset <= next_needed()`), and whether the clip ends with them → the frames that
    /// became final since the last call, per sample `(new_frames × 103)`.
    pub fn push(
        &mut self,
        generator: &Generator,
        speech: &[f32],
        offset: usize,
        end: bool,
        device: &Device,
    ) -> Result<Vec<Vec<f32>>, GenerateError> {
        let dim = generator.speech_dim;
        let n = self.rngs.len();
        let mut out = vec![Vec::new(); n];
        if self.finished {
            return Ok(out);
        }
        self.check_push(speech, dim, offset)?;
        let available = offset + speech.len() / dim;
        if end && available == 0 {
            return Err(input("speech", "no frames".into()));
        }
        if end {
            // Offline, or the stream's last push: every frame left is returned now (an hour's
            // 37 MB is not grown by doubling).
            let left = available.saturating_sub(self.base) * flame_dims::FRAME;
            out.iter_mut().for_each(|o| o.reserve_exact(left));
        }
        let (window, overlap) = (generator.window, generator.overlap);
        let hop = window - overlap;
        loop {
            let start = self.next_start;
            // A window that is not the clip's last needs a frame after it (offline: it is the
            // last exactly when it reaches the clip's end).
            let stop = if start + window < available {
                start + window
            } else if end {
                available
            } else {
                break;
            };
            let last = stop >= available && end;
            let len = stop - start;
            let chunk = &speech[(start - offset) * dim..(stop - offset) * dim];
            // On rayon's pool, as `generate` ([`crate::in_pool`]).
            let rngs = &mut self.rngs;
            let (identity, text) = (&self.identity, &self.text);
            let face = crate::in_pool(|| {
                generator.window_faces(chunk, start..start + len, identity, text, rngs, device)
            });
            self.accumulate(&face, start, len, overlap, last);
            // Frames no later window reaches are final.
            let final_end = if last { stop } else { start + hop };
            self.emit(final_end, &mut out);
            self.base = final_end;
            if last {
                self.finished = true;
                break;
            }
            self.next_start += hop;
        }
        Ok(out)
    }

    /// Refuses features that are not whole `dim`-d frames, start after the frame the next
    /// window needs, or are not finite.
    fn check_push(&self, speech: &[f32], dim: usize, offset: usize) -> Result<(), GenerateError> {
        if !speech.len().is_multiple_of(dim) {
            return Err(input(
                "speech",
                format!(
                    "{} values is not a whole number of {dim}-d frames",
                    speech.len()
                ),
            ));
        }
        if offset > self.next_start {
            return Err(input(
                "speech",
                format!(
                    "features start at frame {offset}, the next window needs frame {}",
                    self.next_start
                ),
            ));
        }
        if let Some(i) = speech.iter().position(|x| !x.is_finite()) {
            return Err(input("speech", format!("non-finite feature at {i}")));
        }
        Ok(())
    }

    /// Adds window `start..start + len`'s faces (`(n × len × 103)`) to the running sums, with a
    /// triangular cross-fade inside the overlaps and full weight elsewhere.
    fn accumulate(&mut self, face: &[f32], start: usize, len: usize, overlap: usize, last: bool) {
        let fd = flame_dims::FRAME;
        let n = self.rngs.len();
        let stop = start + len;
        // Accumulate into frames base.. (start >= base always: hop >= overlap).
        let need = stop - self.base;
        self.weight.resize(need, 0.0);
        for a in &mut self.acc {
            a.resize(need * fd, 0.0);
        }
        if self.acc.is_empty() {
            self.acc = vec![vec![0.0; need * fd]; n];
        }
        for i in 0..len {
            // Triangular cross-fade inside overlaps; full weight elsewhere.
            let ramp_in = if start > 0 {
                ((i + 1) as f32 / (overlap + 1) as f32).min(1.0)
            } else {
                1.0
            };
            let ramp_out = if !last {
                ((len - i) as f32 / (overlap + 1) as f32).min(1.0)
            } else {
                1.0
            };
            let w = ramp_in.min(ramp_out);
            let t = start + i - self.base;
            self.weight[t] += w;
            for (s, o) in self.acc.iter_mut().enumerate() {
                let src = &face[(s * len + i) * fd..(s * len + i + 1) * fd];
                for (dst, v) in o[t * fd..(t + 1) * fd].iter_mut().zip(src) {
                    *dst += w * v;
                }
            }
        }
    }

    /// Moves the frames `base..final_end`, which no later window reaches, into `out` (per
    /// sample, each frame divided by its weight).
    fn emit(&mut self, final_end: usize, out: &mut [Vec<f32>]) {
        let fd = flame_dims::FRAME;
        let k = final_end - self.base;
        for (o, a) in out.iter_mut().zip(&mut self.acc) {
            for (t, w) in self.weight[..k].iter().enumerate() {
                let f = &mut a[t * fd..(t + 1) * fd];
                if *w != 1.0 {
                    for v in f.iter_mut() {
                        *v /= w.max(1e-12);
                    }
                }
            }
            o.extend(a.drain(..k * fd));
        }
        self.weight.drain(..k);
    }
}
