//! BASELINES.md §0.5: the periodic ALiBi self-attention bias, the periodic positional
//! encoding (PPE) and the audio alignment mask, in closed form for any length (the references
//! precompute 600 positions and fail beyond; identical below that).

/// ALiBi slopes for `heads` heads: the geometric sequence starting at `2^(−8/heads)` for a
/// power of two (4 heads: 0.25, 0.0625, 0.015625, 0.00390625 = 0.25^(h+1)); otherwise the
/// closest power of two's slopes followed by every other slope of twice that many, as ALiBi
/// defines them.
pub fn alibi_slopes(heads: usize) -> Vec<f32> {
    fn pow2(n: usize) -> Vec<f64> {
        let start = 2f64.powf(-(2f64.powf(-((n as f64).log2() - 3.0))));
        (0..n).map(|i| start.powi(i as i32 + 1)).collect()
    }
    let heads = heads.max(1);
    let s = if heads.is_power_of_two() {
        pow2(heads)
    } else {
        let closest = 1usize << (usize::BITS - 1 - heads.leading_zeros());
        let mut s = pow2(closest);
        s.extend(
            pow2(2 * closest)
                .into_iter()
                .step_by(2)
                .take(heads - closest),
        );
        s
    };
    s.into_iter().map(|x| x as f32).collect()
}

/// What masked-out logits get: large and finite, so a row without any allowed key cannot
/// turn into NaN (its weights come out uniform instead), and exactly 0 weight otherwise.
pub const MASKED: f32 = -1e9;

/// Self-attention bias `(heads, t, t)` row-major: `−s_h·⌊(i−j)/period⌋` for key `j ≤ i`,
/// [`MASKED`] for `j > i` (causal).
pub fn periodic_bias(heads: usize, t: usize, period: usize) -> Vec<f32> {
    let slopes = alibi_slopes(heads);
    let p = period.max(1);
    let mut out = vec![MASKED; heads * t * t];
    for (h, s) in slopes.iter().enumerate() {
        for i in 0..t {
            for j in 0..=i {
                out[(h * t + i) * t + j] = -s * ((i - j) / p) as f32;
            }
        }
    }
    out
}

/// The one row of [`periodic_bias`] for query `i` over keys `0..=i`, per head `(heads, i+1)`.
pub fn periodic_bias_row(heads: usize, i: usize, period: usize) -> Vec<f32> {
    let slopes = alibi_slopes(heads);
    let p = period.max(1);
    let mut out = Vec::with_capacity(heads * (i + 1));
    for s in &slopes {
        out.extend((0..=i).map(|j| -s * ((i - j) / p) as f32));
    }
    out
}

/// Periodic positional encoding `(t, d)` row-major: the sinusoid of position `pos mod period`
/// (sin on even, cos on odd dimensions, base 10000).
pub fn ppe(t: usize, d: usize, period: usize) -> Vec<f32> {
    (0..t).flat_map(|pos| ppe_row(pos, d, period)).collect()
}

/// Row `pos` of [`ppe`] `(d,)`: what one step of the incremental loop needs.
pub fn ppe_row(pos: usize, d: usize, period: usize) -> Vec<f32> {
    let x = (pos % period.max(1)) as f64;
    let mut out = vec![0.0f32; d];
    for k in (0..d).step_by(2) {
        let freq = (-(k as f64) * (10000f64.ln()) / d as f64).exp();
        out[k] = (x * freq).sin() as f32;
        if k + 1 < d {
            out[k + 1] = (x * freq).cos() as f32;
        }
    }
    out
}

/// Alignment (cross-attention) mask `(t, s)` row-major: face frame `i` may see audio keys
/// `ratio·i .. ratio·i + ratio` (ratio 2 for 50 Hz features at 25 fps, the reference's rule;
/// 1 for features already at the frame rate), 0 there and [`MASKED`] elsewhere.
pub fn alignment_mask(t: usize, s: usize, ratio: usize) -> Vec<f32> {
    (0..t).flat_map(|i| alignment_row(i, s, ratio)).collect()
}

/// Row `i` of [`alignment_mask`] `(s,)`.
pub fn alignment_row(i: usize, s: usize, ratio: usize) -> Vec<f32> {
    let r = ratio.max(1);
    let mut out = vec![MASKED; s];
    out[(r * i).min(s)..(r * i + r).min(s)].fill(0.0);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slopes_are_alibis() {
        assert_eq!(alibi_slopes(4), vec![0.25, 0.0625, 0.015625, 0.00390625]);
        let s8 = alibi_slopes(8);
        assert!((s8[0] - 0.5).abs() < 1e-7 && (s8[7] - 0.5f32.powi(8)).abs() < 1e-9);
        // 6 heads: the 4-head slopes, then slopes 1 and 3 of the 8-head set.
        let s6 = alibi_slopes(6);
        assert_eq!(&s6[..4], &alibi_slopes(4)[..]);
        assert_eq!(s6[4], s8[0]);
        assert_eq!(s6[5], s8[2]);
    }

    #[test]
    fn bias_is_periodic_causal_and_any_length() {
        let (h, t, p) = (4, 700, 25);
        let b = periodic_bias(h, t, p);
        let at = |h: usize, i: usize, j: usize| b[(h * t + i) * t + j];
        assert_eq!(at(0, 30, 4), -0.25); // ⌊26/25⌋ = 1
        assert_eq!(at(0, 30, 5), -0.25);
        assert_eq!(at(0, 30, 6), 0.0); // ⌊24/25⌋ = 0
        assert_eq!(at(1, 660, 0), -0.0625 * 26.0); // past the reference's 600-frame cap
        assert_eq!(at(2, 3, 4), MASKED);
        let row = periodic_bias_row(h, 660, p);
        for hh in 0..h {
            for j in 0..=660 {
                assert_eq!(row[hh * 661 + j], at(hh, 660, j));
            }
        }
    }

    #[test]
    fn ppe_repeats_with_the_period() {
        let (t, d, p) = (80, 64, 25);
        let e = ppe(t, d, p);
        assert_eq!(&e[..d], &e[25 * d..26 * d]);
        assert_eq!(&e[3 * d..4 * d], &e[53 * d..54 * d]);
        assert_eq!(e[0], 0.0);
        assert_eq!(e[1], 1.0);
        // Position 1, dimension 2: sin(1 / 10000^(2/64)).
        assert!((e[d + 2] - (1.0f64 / 10000f64.powf(2.0 / 64.0)).sin() as f32).abs() < 1e-7);
    }

    #[test]
    fn alignment_sees_two_keys_at_50_hz_and_one_at_the_frame_rate() {
        let m = alignment_mask(3, 6, 2);
        assert_eq!(&m[6..12], &[MASKED, MASKED, 0.0, 0.0, MASKED, MASKED]);
        let m = alignment_mask(3, 3, 1);
        assert_eq!(&m[3..6], &[MASKED, 0.0, MASKED]);
    }
}
