//! Streaming generation: 16 kHz audio arrives in pieces, face frames leave as soon as they are
//! final. It is the offline generator's own windowed, cross-faded path
//! ([`vqvae2::Stream`]) run window by window, so with the same features and windowing the
//! frames equal `generate --window W --overlap O`'s bit for bit.
//!
//! What can differ from offline is only the speech features: each window's are computed on
//! a segment fixed by the window (from [`FEATURE_CONTEXT`] frames before it to
//! [`RIGHT_MARGIN`] frames past the frame after it; the last window to the end), not on the
//! whole clip (log-mel floors each clip at 8 decades below its loudest bin; an encoder's
//! padding at the edges). The segments do not depend on how the audio was cut into
//! messages, so the frames do not either.
//!
//! Latency by design (the look-ahead): window `k` covers frames `[k·hop, k·hop + W)` and its
//! first `hop` frames are final once the audio reaches frame `k·hop + W + RIGHT_MARGIN`
//! (it must also know that the window is not the clip's last), i.e. frame `f` waits for
//! between `O + RIGHT_MARGIN + 1` and `W + RIGHT_MARGIN` frames of audio after its own.

use crate::bail;
use crate::error::Result;
use crate::service::{Condition, Service};

/// Frames of audio kept before the next window for its features (the encoders' context).
pub const FEATURE_CONTEXT: usize = 16;
/// Frames of audio past a frame before its features are used.
pub const RIGHT_MARGIN: usize = 2;
/// Samples of 16 kHz audio per face frame.
pub const SAMPLES_PER_FRAME: usize = (speech::SPEECH_RATE / corpus::FPS) as usize;

/// Frames `first..first + n` of one stream, `(n, 103)` row-major, and the samples of audio
/// received when they were computed.
#[derive(Debug, Clone)]
pub struct Frames {
    pub first: usize,
    pub params: Vec<f32>,
    pub audio_samples: usize,
}

/// The designed look-ahead of a windowing, in frames: `(least, most)`.
pub fn lookahead(window: usize, overlap: usize) -> (usize, usize) {
    (overlap + RIGHT_MARGIN + 1, window + RIGHT_MARGIN)
}

/// One stream's state (one sample, seeded like `generate --seed`).
pub struct Session {
    stream: vqvae2::Stream,
    /// Audio from sample `audio_base` on.
    audio: Vec<f32>,
    audio_base: usize,
    received: usize,
    max_samples: usize,
}

impl Session {
    /// A stream with the given identity and text condition; at most `max_samples` of audio.
    pub fn new(
        service: &Service,
        identity: &[f32],
        condition: &Condition,
        seed: u64,
        max_samples: usize,
    ) -> Result<Self> {
        Ok(Self {
            stream: service
                .generator
                .stream(identity, condition.input(), 0..1, seed)?,
            audio: Vec::new(),
            audio_base: 0,
            received: 0,
            max_samples,
        })
    }

    pub fn received(&self) -> usize {
        self.received
    }

    pub fn emitted(&self) -> usize {
        self.stream.emitted()
    }

    /// Whether the stream has ended and every frame was returned.
    pub fn is_finished(&self) -> bool {
        self.stream.is_finished()
    }

    /// Appends audio (16 kHz mono in [−1, 1]) and, when it completes a window or `end`
    /// closes the stream, runs the generator: the frames that became final.
    pub fn push(&mut self, service: &Service, samples: &[f32], end: bool) -> Result<Frames> {
        let first = self.stream.emitted();
        let none = |s: &Self| Frames {
            first,
            params: Vec::new(),
            audio_samples: s.received,
        };
        if self.stream.is_finished() {
            return Ok(none(self));
        }
        if self.received + samples.len() > self.max_samples {
            bail!(
                "the stream exceeds {:.0} s of audio",
                self.max_samples as f64 / speech::SPEECH_RATE as f64
            );
        }
        if let Some(i) = samples.iter().position(|x| !x.is_finite()) {
            bail!("audio sample {} is not finite", self.received + i);
        }
        self.audio.extend_from_slice(samples);
        self.received += samples.len();
        let total_frames = Service::frames_of(self.received);
        if end && total_frames == 0 {
            bail!("the stream ended before one face frame (40 ms) of audio");
        }
        // One window at a time, each from a segment of audio fixed by the window alone
        // (FEATURE_CONTEXT frames before it to RIGHT_MARGIN frames past the frame after it),
        // so the frames do not depend on how the audio was cut into messages.
        let mut params = Vec::new();
        while let Some(out) = self.next_window(service, total_frames, end)? {
            params.extend(out);
            if self.stream.is_finished() {
                break;
            }
        }
        Ok(Frames {
            first,
            params,
            audio_samples: self.received,
        })
    }

    /// The next window, when its audio is all here (or `end` says no more comes): the first
    /// sample's frames it made final; `None` when it must wait.
    fn next_window(
        &mut self,
        service: &Service,
        total_frames: usize,
        end: bool,
    ) -> Result<Option<Vec<f32>>> {
        let (window, _) = service.generator.window();
        let dim = service.generator.speech_dim();
        let next = self.stream.next_needed();
        // A window that is not the last needs the frame after it (vqvae2::Stream::push) and
        // RIGHT_MARGIN more, as whole frames of audio (`total_frames` rounds a half frame up:
        // a segment cut there would depend on when the audio arrived).
        let stop = next + window + 1;
        let not_last = stop + RIGHT_MARGIN <= self.received / SAMPLES_PER_FRAME;
        if !not_last && !end {
            return Ok(None);
        }
        let seg_first = next.saturating_sub(FEATURE_CONTEXT);
        let seg_start = seg_first * SAMPLES_PER_FRAME - self.audio_base;
        let (stop, seg_end) = if not_last {
            (
                stop,
                (stop + RIGHT_MARGIN) * SAMPLES_PER_FRAME - self.audio_base,
            )
        } else {
            (total_frames, self.audio.len())
        };
        let segment = &self.audio[seg_start..seg_end];
        // The segment's own frame count, so that its frames keep the clip's 25 fps grid
        // (asking for fewer would stretch them); then the frames the window uses.
        let feats = service.features(
            speech::Samples::Memory(segment),
            Service::frames_of(segment.len()),
            false,
        )?;
        let from = (next - seg_first) * dim;
        let to = ((stop - seg_first) * dim).min(feats.len());
        let out = self.stream.push(
            &service.generator,
            &feats[from..to],
            next,
            !not_last,
            &service.device,
        )?;
        // Drop the audio no later window needs.
        let keep_from =
            self.stream.next_needed().saturating_sub(FEATURE_CONTEXT) * SAMPLES_PER_FRAME;
        if keep_from > self.audio_base {
            self.audio.drain(..keep_from - self.audio_base);
            self.audio_base = keep_from;
        }
        Ok(Some(out.into_iter().next().unwrap_or_default()))
    }
}
