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
/// identity vector `(n_ids,)` and the text embedding `(text_dim,)`.
#[derive(Debug, Clone, Copy)]
pub struct Request<'a> {
    pub speech: &'a [f32],
    pub frames: usize,
    pub identity: &'a [f32],
    pub text: &'a [f32],
}

/// A trained model ready to generate: the frozen stage 1 and stage 2, both in evaluation mode.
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
        let mut out = Vec::with_capacity(samples);
        for first in (0..samples).step_by(MAX_BATCH) {
            let n = MAX_BATCH.min(samples - first);
            out.extend(self.generate_batch(request, first..first + n, seed, device));
        }
        Ok(out)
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
        let tx = Tensor::<2>::from_data(
            TensorData::new(request.text.to_vec(), [1, request.text.len()]),
            device,
        );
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
        if text.len() != self.text_dim {
            return Err(input(
                "text embedding",
                format!("{} values, the model takes {}", text.len(), self.text_dim),
            ));
        }
        if identity.iter().chain(text).any(|x| !x.is_finite()) {
            return Err(input("conditions", "non-finite value".into()));
        }
        if samples == 0 {
            return Err(input("samples", "at least one sample is needed".into()));
        }
        Ok(())
    }

    /// The samples `ks` in one batch per window.
    fn generate_batch(
        &self,
        request: &Request,
        ks: std::ops::Range<usize>,
        seed: u64,
        device: &Device,
    ) -> Vec<Vec<f32>> {
        let (speech, frames) = (request.speech, request.frames);
        let (identity, text) = (request.identity, request.text);
        let n = ks.len();
        let dim = self.speech_dim;
        let fd = flame_dims::FRAME;
        let mut rngs: Vec<ChaCha8Rng> = ks
            .map(|k| ChaCha8Rng::seed_from_u64(Self::sample_seed(seed, k)))
            .collect();
        let mut out = vec![vec![0.0f32; frames * fd]; n];
        let mut weight = vec![0.0f32; frames];
        let repeat =
            |row: &[f32]| -> Vec<f32> { row.iter().copied().cycle().take(row.len() * n).collect() };
        let id = Tensor::<2>::from_data(
            TensorData::new(repeat(identity), [n, identity.len()]),
            device,
        );
        let tx = Tensor::<2>::from_data(TensorData::new(repeat(text), [n, text.len()]), device);
        let (window, overlap) = (self.window, self.overlap);
        let hop = window - overlap;
        let mut start = 0;
        loop {
            let end = (start + window).min(frames);
            let len = end - start;
            let chunk = &speech[start * dim..end * dim];
            let x = Tensor::<3>::from_data(TensorData::new(repeat(chunk), [n, len, dim]), device);
            let face = self
                .stage2
                .forward(
                    &self.stage1,
                    x,
                    &vec![len; n],
                    &id,
                    &tx,
                    Codes::Sample {
                        tau: self.tau,
                        rngs: &mut rngs,
                    },
                )
                .face
                .into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .expect("f32 faces");
            for i in 0..len {
                // Triangular cross-fade inside overlaps; full weight elsewhere.
                let ramp_in = if start > 0 {
                    ((i + 1) as f32 / (overlap + 1) as f32).min(1.0)
                } else {
                    1.0
                };
                let ramp_out = if end < frames {
                    ((len - i) as f32 / (overlap + 1) as f32).min(1.0)
                } else {
                    1.0
                };
                let w = ramp_in.min(ramp_out);
                let t = start + i;
                weight[t] += w;
                for (s, o) in out.iter_mut().enumerate() {
                    let src = &face[(s * len + i) * fd..(s * len + i + 1) * fd];
                    for (dst, v) in o[t * fd..(t + 1) * fd].iter_mut().zip(src) {
                        *dst += w * v;
                    }
                }
            }
            if end >= frames {
                break;
            }
            start += hop;
        }
        for o in &mut out {
            for (t, w) in weight.iter().enumerate() {
                if *w != 1.0 {
                    for v in &mut o[t * fd..(t + 1) * fd] {
                        *v /= w.max(1e-12);
                    }
                }
            }
        }
        out
    }
}
