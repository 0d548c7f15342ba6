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

/// Training-time augmentation of a clip (off by default): a random change of speed, the clip
/// resampled linearly (faces and any per-frame features alike, so speech stays aligned), and a
/// random start, up to `shift` leading frames dropped, so that the model's T/8 and T/16 code
/// grids do not always meet a clip's motion at the same phase.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Augment {
    /// Largest relative change of speed: the speed factor is uniform in `[1 − s, 1 + s]`
    /// (0: off; at most 0.5).
    #[serde(default)]
    pub stretch: f32,
    /// Most leading frames dropped (0: off).
    #[serde(default)]
    pub shift: usize,
}

/// The shortest clip an augmentation leaves (one T/16 position).
const MIN_AUGMENTED: usize = PAD_MULTIPLE;

impl Augment {
    pub fn is_off(&self) -> bool {
        self.stretch == 0.0 && self.shift == 0
    }

    /// Checks the ranges; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(0.0..=0.5).contains(&self.stretch) {
            return Err(format!(
                "augment stretch {}: must be in [0, 0.5]",
                self.stretch
            ));
        }
        Ok(())
    }

    /// Source positions (fractional frames) of an augmented copy of a clip of `frames`
    /// frames, at most `window` long. Off, it draws nothing from `rng` and is a plain
    /// [`random_crop`].
    pub fn positions(&self, frames: usize, window: usize, rng: &mut impl Rng) -> Vec<f32> {
        if self.is_off() || frames < 2 {
            let s = random_crop(0, frames, window, rng);
            return (s.start..s.start + s.len).map(|i| i as f32).collect();
        }
        let speed = if self.stretch > 0.0 {
            1.0 + rng.gen_range(-self.stretch..=self.stretch)
        } else {
            1.0
        };
        // New length: the same motion `speed` times faster.
        let len =
            (((frames - 1) as f32 / speed).round() as usize + 1).max(MIN_AUGMENTED.min(frames));
        let step = (frames - 1) as f32 / (len - 1) as f32;
        let drop = if self.shift > 0 {
            rng.gen_range(0..=self.shift)
                .min(len.saturating_sub(MIN_AUGMENTED))
        } else {
            0
        };
        let kept = len - drop;
        let start = drop
            + if kept > window {
                rng.gen_range(0..=kept - window)
            } else {
                0
            };
        let end = (start + window).min(len);
        (start..end)
            .map(|j| (j as f32 * step).min((frames - 1) as f32))
            .collect()
    }
}

/// Rows of `src` (`(frames, dim)` row-major) at fractional `positions`, linearly
/// interpolated; integral positions return the rows exactly.
pub fn resample(src: &[f32], dim: usize, positions: &[f32]) -> Vec<f32> {
    let frames = src.len() / dim.max(1);
    let mut out = Vec::with_capacity(positions.len() * dim);
    for &p in positions {
        let i = (p.floor() as usize).min(frames.saturating_sub(1));
        let w = p - i as f32;
        let a = &src[i * dim..(i + 1) * dim];
        if w == 0.0 || i + 1 >= frames {
            out.extend_from_slice(a);
        } else {
            let b = &src[(i + 1) * dim..(i + 2) * dim];
            out.extend(a.iter().zip(b).map(|(x, y)| x + w * (y - x)));
        }
    }
    out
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

    #[test]
    fn augmentation_off_is_the_plain_crop_and_draws_the_same() {
        let mut a = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut b = a.clone();
        let off = Augment::default();
        for frames in [40usize, 300] {
            let p = off.positions(frames, 256, &mut a);
            let s = random_crop(0, frames, 256, &mut b);
            let want: Vec<f32> = (s.start..s.start + s.len).map(|i| i as f32).collect();
            assert_eq!(p, want);
        }
        assert_eq!(a.gen_range(0..1_000_000u32), b.gen_range(0..1_000_000u32));
    }

    #[test]
    fn augmented_positions_change_speed_and_start_within_their_bounds() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let aug = Augment {
            stretch: 0.2,
            shift: 7,
        };
        let (mut shortest, mut longest, mut dropped_most) = (usize::MAX, 0, 0.0f32);
        for _ in 0..2000 {
            let p = aug.positions(51, 256, &mut rng);
            // Speed in [0.8, 1.2] (steps 0.79..1.19 after rounding the length): 50 source steps over 41.7..62.5 output steps, less the
            // dropped start.
            assert!(p.len() >= 51 * 10 / 12 - 8 && p.len() <= 64, "{}", p.len());
            assert!(p.windows(2).all(|w| {
                let d = w[1] - w[0];
                (0.78..=1.22).contains(&d)
            }));
            assert!(p[0] >= 0.0 && *p.last().unwrap() <= 50.0);
            // At most 7 output frames dropped, each at most 1.2 source frames.
            assert!(p[0] <= 7.0 * 1.2 + 1e-4);
            shortest = shortest.min(p.len());
            longest = longest.max(p.len());
            dropped_most = dropped_most.max(p[0]);
        }
        assert!(shortest < 40 && longest > 60 && dropped_most > 6.0);
        // Long clips are cropped to the window.
        assert!(aug.positions(1000, 256, &mut rng).len() == 256);
        // Too short to shift: it keeps the minimum.
        assert!(aug.positions(16, 256, &mut rng).len() >= 16);
        assert!(
            Augment {
                stretch: 0.6,
                shift: 0
            }
            .validate()
            .is_err()
        );
    }

    #[test]
    fn resampling_interpolates_linearly_and_keeps_integral_rows() {
        // Row t of a 2-wide clip is (t, 10 − 2t): linear, so interpolation is exact.
        let src: Vec<f32> = (0..6)
            .flat_map(|t| [t as f32, 10.0 - 2.0 * t as f32])
            .collect();
        let out = resample(&src, 2, &[0.0, 0.5, 2.25, 5.0]);
        let want = [0.0, 10.0, 0.5, 9.0, 2.25, 5.5, 5.0, 0.0];
        for (o, w) in out.iter().zip(want) {
            assert!((o - w).abs() < 1e-6, "{out:?}");
        }
        assert_eq!(resample(&src, 2, &[3.0]), vec![3.0, 4.0]);
    }
}
