//! Encoder frames (≈50 Hz) → exactly `T` face frames.

/// Linearly interpolates `(n_in, dim)` row-major features to `(n_out, dim)`, treating both
/// as uniform samplings of the same time span (`align_corners = False`, as PyTorch's
/// `F.interpolate(mode="linear")` that the reference code uses).
pub fn interpolate(features: &[f32], n_in: usize, dim: usize, n_out: usize) -> Vec<f32> {
    assert_eq!(features.len(), n_in * dim, "features must be (n_in, dim)");
    let mut r = Resampler::new(n_in, n_out, dim);
    for frame in features.chunks_exact(dim.max(1)).take(n_in) {
        r.push(frame);
    }
    r.finish()
}

/// The two input frames and the weight of the second that output frame `t` of `n_out`
/// interpolates from `n_in` (PyTorch's `interpolate(mode="linear", align_corners=False)`).
fn source(t: usize, n_in: usize, n_out: usize) -> (usize, usize, f32) {
    let scale = n_in as f64 / n_out as f64;
    let src = ((t as f64 + 0.5) * scale - 0.5).max(0.0);
    let i0 = (src.floor() as usize).min(n_in - 1);
    let i1 = (i0 + 1).min(n_in - 1);
    (i0, i1, (src - i0 as f64) as f32)
}

/// Takes frames in order, one at a time.
pub trait FrameSink {
    fn push(&mut self, frame: &[f32]);
}

/// [`interpolate`] over frames that arrive in order: each output frame is written as soon as
/// both its input frames have come, and only the input frames a later output still needs are
/// held, so a long sequence is never held at the input rate.
pub struct Resampler {
    n_in: usize,
    n_out: usize,
    dim: usize,
    out: Vec<f32>,
    /// The next output frame to write.
    next: usize,
    /// Input frames `[base, base + held.len() / dim)`.
    base: usize,
    held: Vec<f32>,
}

impl Resampler {
    pub fn new(n_in: usize, n_out: usize, dim: usize) -> Self {
        Self {
            n_in,
            n_out,
            dim,
            out: Vec::with_capacity(n_out * dim),
            next: 0,
            base: 0,
            held: Vec::new(),
        }
    }

    /// The `(n_out, dim)` frames; zeros where inputs never came (none when `n_in` is 0).
    pub fn finish(mut self) -> Vec<f32> {
        self.out.resize(self.n_out * self.dim, 0.0);
        self.out
    }
}

impl FrameSink for Resampler {
    fn push(&mut self, frame: &[f32]) {
        let d = self.dim;
        self.held.extend_from_slice(&frame[..d]);
        let have = self.base + self.held.len() / d.max(1);
        while self.next < self.n_out {
            let (i0, i1, w) = source(self.next, self.n_in, self.n_out);
            if i1 >= have {
                break;
            }
            let a = &self.held[(i0 - self.base) * d..][..d];
            let b = &self.held[(i1 - self.base) * d..][..d];
            self.out
                .extend(a.iter().zip(b).map(|(&x, &y)| x + (y - x) * w));
            self.next += 1;
        }
        // Inputs before the next output's first are no longer needed.
        if self.next < self.n_out {
            let keep_from = source(self.next, self.n_in, self.n_out).0.min(have);
            if keep_from > self.base {
                self.held.drain(..(keep_from - self.base) * d);
                self.base = keep_from;
            }
        }
    }
}

/// Face frames covered by `samples` of audio at `rate` Hz and `fps`.
pub fn face_frames(samples: usize, rate: u32, fps: u32) -> usize {
    ((samples as u64 * fps as u64 + rate as u64 / 2) / rate as u64) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_matches_pytorch_linear() {
        // torch.nn.functional.interpolate(torch.arange(4.).view(1,1,4), size=6, mode="linear")
        let out = interpolate(&[0.0, 1.0, 2.0, 3.0], 4, 1, 6);
        let want = [0.0, 0.5, 1.1667, 1.8333, 2.5, 3.0];
        for (o, w) in out.iter().zip(want) {
            assert!((o - w).abs() < 1e-3, "{out:?}");
        }
        // Identity when the lengths agree; constant stays constant when downsampling.
        assert_eq!(
            interpolate(&[1.0, 2.0, 3.0, 4.0], 2, 2, 2),
            vec![1.0, 2.0, 3.0, 4.0]
        );
        assert!(interpolate(&[5.0; 10], 10, 1, 3).iter().all(|&v| v == 5.0));
        // F.interpolate(torch.arange(6.).view(1,1,6), size=4, mode="linear")
        let out = interpolate(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0], 6, 1, 4);
        assert_eq!(out, vec![0.25, 1.75, 3.25, 4.75]);
    }

    /// The interpolation written out over the whole input at once (the form before the
    /// resampler).
    fn direct(x: &[f32], n_in: usize, dim: usize, n_out: usize) -> Vec<f32> {
        let scale = n_in as f64 / n_out as f64;
        let mut out = vec![0.0; n_out * dim];
        for t in 0..n_out {
            let src = ((t as f64 + 0.5) * scale - 0.5).max(0.0);
            let i0 = (src.floor() as usize).min(n_in - 1);
            let i1 = (i0 + 1).min(n_in - 1);
            let w = (src - i0 as f64) as f32;
            for c in 0..dim {
                let (a, b) = (x[i0 * dim + c], x[i1 * dim + c]);
                out[t * dim + c] = a + (b - a) * w;
            }
        }
        out
    }

    /// Fed in order, the resampler holds at most the frames of the outputs still to come
    /// (50 Hz → 25 fps: two or three), whatever the length, and gives what [`interpolate`]
    /// gives; outputs whose inputs never came are zeros.
    #[test]
    fn the_resampler_holds_a_few_frames_and_matches_interpolate() {
        let (n_in, dim) = (10_001, 3);
        let x: Vec<f32> = (0..n_in * dim).map(|i| (i as f32 * 0.37).sin()).collect();
        for n_out in [5_000, 7_777, 12_345] {
            let mut r = Resampler::new(n_in, n_out, dim);
            let mut most = 0;
            for f in x.chunks_exact(dim) {
                r.push(f);
                most = most.max(r.held.len() / dim);
            }
            assert!(most <= 3, "{n_out}: held {most} frames");
            assert_eq!(r.finish(), direct(&x, n_in, dim, n_out));
        }
        let mut r = Resampler::new(4, 2, 1);
        r.push(&[1.0]);
        assert_eq!(r.finish(), vec![0.0, 0.0]);
    }

    #[test]
    fn frames_from_samples() {
        assert_eq!(face_frames(16_000, 16_000, 25), 25);
        assert_eq!(face_frames(640 * 7, 16_000, 25), 7);
    }
}
