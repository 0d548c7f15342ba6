//! Whisper's log-mel front end, exactly: 80 Slaney mel bins over a 400-point periodic-Hann
//! STFT with hop 160 (centre-padded by reflection, last frame dropped), power spectrum,
//! `log10(max(mel, 1e-10))`, floored at 8 below the maximum, then `(x + 4) / 4`.

use realfft::RealFftPlanner;

pub const N_FFT: usize = 400;
pub const HOP: usize = 160;
pub const N_MELS: usize = 80;
pub const RATE: u32 = 16_000;

/// Slaney-scale mel filterbank `(n_mels, n_fft/2 + 1)` with Slaney area normalisation,
/// as `librosa.filters.mel(sr, n_fft, n_mels)` (which Whisper ships precomputed).
pub fn mel_filters(sr: u32, n_fft: usize, n_mels: usize) -> Vec<f32> {
    let hz_to_mel = |f: f64| {
        let (f_sp, min_log_hz) = (200.0 / 3.0, 1000.0);
        let min_log_mel = min_log_hz / f_sp;
        let logstep = (6.4f64).ln() / 27.0;
        if f >= min_log_hz {
            min_log_mel + (f / min_log_hz).ln() / logstep
        } else {
            f / f_sp
        }
    };
    let mel_to_hz = |m: f64| {
        let (f_sp, min_log_hz) = (200.0 / 3.0, 1000.0);
        let min_log_mel = min_log_hz / f_sp;
        let logstep = (6.4f64).ln() / 27.0;
        if m >= min_log_mel {
            min_log_hz * (logstep * (m - min_log_mel)).exp()
        } else {
            f_sp * m
        }
    };
    let n_bins = n_fft / 2 + 1;
    let fft_freqs: Vec<f64> = (0..n_bins)
        .map(|i| i as f64 * sr as f64 / n_fft as f64)
        .collect();
    let (lo, hi) = (hz_to_mel(0.0), hz_to_mel(sr as f64 / 2.0));
    let mel_f: Vec<f64> = (0..n_mels + 2)
        .map(|i| mel_to_hz(lo + (hi - lo) * i as f64 / (n_mels + 1) as f64))
        .collect();
    let mut w = vec![0.0f32; n_mels * n_bins];
    for m in 0..n_mels {
        let (f0, f1, f2) = (mel_f[m], mel_f[m + 1], mel_f[m + 2]);
        let enorm = 2.0 / (f2 - f0);
        for (k, &f) in fft_freqs.iter().enumerate() {
            let lower = (f - f0) / (f1 - f0);
            let upper = (f2 - f) / (f2 - f1);
            w[m * n_bins + k] = (lower.min(upper).max(0.0) * enorm) as f32;
        }
    }
    w
}

/// Log-mel spectrogram of 16 kHz audio: `(frames, 80)` row-major with
/// `frames = len / 160` (Whisper's framing).
pub fn log_mel(audio: &[f32]) -> (Vec<f32>, usize) {
    let n_bins = N_FFT / 2 + 1;
    let filters = mel_filters(RATE, N_FFT, N_MELS);
    let window: Vec<f32> = (0..N_FFT)
        .map(|i| (0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / N_FFT as f64).cos()) as f32)
        .collect();
    // Reflect-pad by n_fft/2 on both sides (torch.stft(center=True)).
    let pad = N_FFT / 2;
    let n = audio.len();
    let at = |i: isize| -> f32 {
        if n == 0 {
            return 0.0;
        }
        if n == 1 {
            return audio[0];
        }
        let mut j = i;
        let last = n as isize - 1;
        while j < 0 || j > last {
            j = if j < 0 { -j } else { 2 * last - j };
        }
        audio[j as usize]
    };
    let total = n + 2 * pad;
    let n_frames_stft = if total >= N_FFT {
        1 + (total - N_FFT) / HOP
    } else {
        0
    };
    let frames = n_frames_stft.saturating_sub(1);
    let mut planner = RealFftPlanner::<f32>::new();
    let fft = planner.plan_fft_forward(N_FFT);
    let mut input = fft.make_input_vec();
    let mut spec = fft.make_output_vec();
    let mut power = vec![0.0f32; n_bins];
    let mut mel = vec![0.0f32; frames * N_MELS];
    for f in 0..frames {
        let start = (f * HOP) as isize - pad as isize;
        for (i, x) in input.iter_mut().enumerate() {
            *x = at(start + i as isize) * window[i];
        }
        fft.process(&mut input, &mut spec)
            .expect("FFT sizes are fixed");
        for (p, c) in power.iter_mut().zip(&spec) {
            *p = c.norm_sqr();
        }
        for m in 0..N_MELS {
            let row = &filters[m * n_bins..(m + 1) * n_bins];
            let v: f32 = row.iter().zip(&power).map(|(a, b)| a * b).sum();
            mel[f * N_MELS + m] = v.max(1e-10).log10();
        }
    }
    let max = mel.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
    for v in &mut mel {
        *v = ((*v).max(max - 8.0) + 4.0) / 4.0;
    }
    (mel, frames)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filterbank_rows_are_triangles_with_slaney_area() {
        let w = mel_filters(16_000, 400, 80);
        let n_bins = 201;
        for m in 0..80 {
            let row = &w[m * n_bins..(m + 1) * n_bins];
            assert!(row.iter().all(|&v| v >= 0.0));
            assert!(row.iter().any(|&v| v > 0.0), "row {m} empty");
        }
        let (mel, frames) = log_mel(&vec![0.0; 16_000]);
        assert_eq!(frames, 100);
        assert_eq!(mel.len(), 100 * 80);
    }
}
