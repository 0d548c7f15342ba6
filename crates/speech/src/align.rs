//! Encoder frames (≈50 Hz) → exactly `T` face frames.

/// Linearly interpolates `(n_in, dim)` row-major features to `(n_out, dim)`, treating both
/// as uniform samplings of the same time span (`align_corners = False`, as PyTorch's
/// `F.interpolate(mode="linear")` that the reference code uses).
pub fn interpolate(features: &[f32], n_in: usize, dim: usize, n_out: usize) -> Vec<f32> {
    assert_eq!(features.len(), n_in * dim, "features must be (n_in, dim)");
    let mut out = vec![0.0; n_out * dim];
    if n_in == 0 || n_out == 0 {
        return out;
    }
    let scale = n_in as f64 / n_out as f64;
    for t in 0..n_out {
        let src = ((t as f64 + 0.5) * scale - 0.5).max(0.0);
        let i0 = (src.floor() as usize).min(n_in - 1);
        let i1 = (i0 + 1).min(n_in - 1);
        let w = (src - i0 as f64) as f32;
        let (a, b) = (&features[i0 * dim..][..dim], &features[i1 * dim..][..dim]);
        for (o, (&x, &y)) in out[t * dim..][..dim].iter_mut().zip(a.iter().zip(b)) {
            *o = x + (y - x) * w;
        }
    }
    out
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
    }

    #[test]
    fn frames_from_samples() {
        assert_eq!(face_frames(16_000, 16_000, 25), 25);
        assert_eq!(face_frames(640 * 7, 16_000, 25), 7);
    }
}
