//! Batching without dropping frames: pad to a multiple of 16 with a validity mask; training
//! takes random crops (with the matching audio span), evaluation takes whole clips.

use rand::Rng;

use crate::clip::{FRAME_DIM, SAMPLES_PER_FRAME};

pub const PAD_MULTIPLE: usize = 16;
pub const DEFAULT_WINDOW: usize = 256;

pub fn padded_len(t: usize) -> usize {
    t.div_ceil(PAD_MULTIPLE).max(1) * PAD_MULTIPLE
}

/// Frames `start..start + len` of clip `clip`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Span {
    pub clip: usize,
    pub start: usize,
    pub len: usize,
}

impl Span {
    /// The matching audio samples at 16 kHz.
    pub fn audio_range(&self) -> std::ops::Range<usize> {
        self.start * SAMPLES_PER_FRAME..(self.start + self.len) * SAMPLES_PER_FRAME
    }
}

/// A random window of at most `window` frames (the whole clip when it is shorter).
pub fn random_crop(clip: usize, frames: usize, window: usize, rng: &mut impl Rng) -> Span {
    if frames <= window {
        return Span {
            clip,
            start: 0,
            len: frames,
        };
    }
    Span {
        clip,
        start: rng.gen_range(0..=frames - window),
        len: window,
    }
}

/// Whole clips in order, `batch_size` at a time: every frame appears exactly once.
pub fn eval_spans(frames: &[(usize, usize)], batch_size: usize) -> Vec<Vec<Span>> {
    frames
        .chunks(batch_size.max(1))
        .map(|chunk| {
            chunk
                .iter()
                .map(|&(clip, len)| Span {
                    clip,
                    start: 0,
                    len,
                })
                .collect()
        })
        .collect()
}

/// Padded face parameters of a batch: `(B, T_pad, 103)` row-major, zeros after each length.
#[derive(Clone, Debug, PartialEq)]
pub struct FaceBatch {
    pub spans: Vec<Span>,
    pub t_padded: usize,
    pub lengths: Vec<usize>,
    pub face: Vec<f32>,
}

impl FaceBatch {
    /// `face_of(clip)` returns the clip's `(frames, 103)` parameters.
    pub fn assemble<'a>(spans: &[Span], face_of: impl Fn(usize) -> &'a [f32]) -> Self {
        let t_padded = padded_len(spans.iter().map(|s| s.len).max().unwrap_or(1));
        let mut face = vec![0.0; spans.len() * t_padded * FRAME_DIM];
        for (b, s) in spans.iter().enumerate() {
            let src = &face_of(s.clip)[s.start * FRAME_DIM..(s.start + s.len) * FRAME_DIM];
            face[b * t_padded * FRAME_DIM..][..src.len()].copy_from_slice(src);
        }
        Self {
            spans: spans.to_vec(),
            t_padded,
            lengths: spans.iter().map(|s| s.len).collect(),
            face,
        }
    }

    /// `(B, T_pad)` validity mask, 1 for real frames.
    pub fn mask(&self) -> Vec<f32> {
        let mut m = vec![0.0; self.lengths.len() * self.t_padded];
        for (b, &l) in self.lengths.iter().enumerate() {
            m[b * self.t_padded..][..l].fill(1.0);
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn every_frame_once_in_evaluation_order() {
        let lens = [5usize, 17, 33, 1, 16];
        let faces: Vec<Vec<f32>> = lens
            .iter()
            .enumerate()
            .map(|(c, &t)| {
                (0..t * FRAME_DIM)
                    .map(|i| (c * 10_000 + i) as f32)
                    .collect()
            })
            .collect();
        let frames: Vec<(usize, usize)> = lens.iter().copied().enumerate().collect();
        let mut seen = Vec::new();
        for spans in eval_spans(&frames, 2) {
            let b = FaceBatch::assemble(&spans, |c| &faces[c]);
            assert_eq!(b.t_padded % PAD_MULTIPLE, 0);
            let mask = b.mask();
            for (i, s) in spans.iter().enumerate() {
                for t in 0..b.t_padded {
                    let row = &b.face[(i * b.t_padded + t) * FRAME_DIM..][..FRAME_DIM];
                    if t < s.len {
                        assert_eq!(mask[i * b.t_padded + t], 1.0);
                        seen.push((s.clip, row[0]));
                    } else {
                        assert_eq!(mask[i * b.t_padded + t], 0.0);
                        assert!(row.iter().all(|&v| v == 0.0));
                    }
                }
            }
        }
        let want: Vec<(usize, f32)> = lens
            .iter()
            .enumerate()
            .flat_map(|(c, &t)| (0..t).map(move |f| (c, (c * 10_000 + f * FRAME_DIM) as f32)))
            .collect();
        assert_eq!(seen, want);
    }

    #[test]
    fn crops_stay_inside_and_short_clips_are_whole() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        for _ in 0..200 {
            let s = random_crop(0, 300, 256, &mut rng);
            assert!(s.start + s.len <= 300 && s.len == 256);
        }
        assert_eq!(
            random_crop(1, 40, 256, &mut rng),
            Span {
                clip: 1,
                start: 0,
                len: 40
            }
        );
        let s = Span {
            clip: 0,
            start: 2,
            len: 3,
        };
        assert_eq!(s.audio_range(), 1280..3200);
        assert_eq!(padded_len(16), 16);
        assert_eq!(padded_len(17), 32);
    }
}
