//! Speech augmentation for stage 2's training: copies of a clip's audio as a user's
//! recording may sound — in a reverberant room, over background noise at some SNR, through a
//! band-limited channel (a telephone's 300–3400 Hz, or a low-pass at 4–7 kHz), quieter or
//! louder (clipped at full scale). A copy has the clip's length, so its face is the clip's.
//! Tempo is changed elsewhere, on features and face together (`batch::Augment::stretch`);
//! pitch alone is not changed.
//!
//! Each training clip has `copies` copies, each drawn from the seed, the clip's name and the
//! copy's index (the same on every run and machine, so their speech features are computed
//! once and cached).

use biquad::{Biquad, Coefficients, DirectForm2Transposed, ToHertz, Type};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use realfft::RealFftPlanner;
use serde::{Deserialize, Serialize};

use crate::SAMPLE_RATE;

/// How stage 2's training items take degraded copies (off in runs written before it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Degrade {
    /// Share of training items that take one of their clip's copies (0: off).
    pub share: f64,
    /// Copies per training clip (1 to 8).
    pub copies: usize,
    /// Level change, uniform in `[min_gain_db, max_gain_db]`.
    pub min_gain_db: f64,
    pub max_gain_db: f64,
    /// Shares of copies through a telephone band and through a low-pass at 4–7 kHz (the rest
    /// keep the full band).
    pub telephone_share: f64,
    pub lowpass_share: f64,
    /// Share of copies with noise (white, pink or brown, equally often) at an SNR uniform in
    /// `[min_snr_db, max_snr_db]` against the clip's RMS.
    pub noise_share: f64,
    pub min_snr_db: f64,
    pub max_snr_db: f64,
    /// Share of copies in a room: an exponentially decaying impulse response with a
    /// reverberation time uniform in `[min_rt60_s, max_rt60_s]` and a direct-to-reverberant
    /// ratio uniform in 0–10 dB.
    pub reverb_share: f64,
    pub min_rt60_s: f64,
    pub max_rt60_s: f64,
    pub seed: u64,
}

impl Default for Degrade {
    fn default() -> Self {
        Self {
            share: 0.0,
            copies: 2,
            min_gain_db: -20.0,
            max_gain_db: 6.0,
            telephone_share: 0.3,
            lowpass_share: 0.3,
            noise_share: 0.6,
            min_snr_db: 5.0,
            max_snr_db: 30.0,
            reverb_share: 0.4,
            min_rt60_s: 0.2,
            max_rt60_s: 0.8,
            seed: 0,
        }
    }
}

/// The channel's band.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum Band {
    Full,
    /// A 4th-order Butterworth low-pass at this frequency (Hz).
    LowPass(f64),
    /// 4th-order Butterworth high-pass at 300 Hz and low-pass at 3400 Hz.
    Telephone,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Colour {
    White,
    Pink,
    Brown,
}

/// What one copy went through, in this order: room, noise, band, gain.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Recipe {
    /// Reverberation time and direct-to-reverberant ratio (dB).
    pub reverb: Option<(f64, f64)>,
    /// Noise colour and SNR (dB).
    pub noise: Option<(Colour, f64)>,
    pub band: Band,
    pub gain_db: f64,
}

impl Degrade {
    pub fn is_off(&self) -> bool {
        self.share == 0.0
    }

    /// Checks the ranges; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        for (name, x) in [
            ("share", self.share),
            ("telephone_share", self.telephone_share),
            ("lowpass_share", self.lowpass_share),
            ("noise_share", self.noise_share),
            ("reverb_share", self.reverb_share),
        ] {
            if !(0.0..=1.0).contains(&x) {
                return Err(format!("degrade.{name} {x}: must be a share in [0, 1]"));
            }
        }
        if self.telephone_share + self.lowpass_share > 1.0 {
            return Err("degrade: telephone_share + lowpass_share must be at most 1".into());
        }
        if !(1..=8).contains(&self.copies) {
            return Err(format!("degrade.copies {}: 1 to 8", self.copies));
        }
        let range = |name: &str, lo: f64, hi: f64, min: f64, max: f64| {
            if min <= lo && lo <= hi && hi <= max {
                Ok(())
            } else {
                Err(format!(
                    "degrade: {name} {lo} to {hi}: need {min} <= min <= max <= {max}"
                ))
            }
        };
        range("gain_db", self.min_gain_db, self.max_gain_db, -60.0, 20.0)?;
        range("snr_db", self.min_snr_db, self.max_snr_db, -10.0, 60.0)?;
        range("rt60_s", self.min_rt60_s, self.max_rt60_s, 0.05, 2.0)
    }

    fn rng(&self, name: &str, k: usize) -> ChaCha8Rng {
        let key = crate::text::fnv1a(format!("{name}#{k}").as_bytes());
        ChaCha8Rng::seed_from_u64(self.seed ^ key)
    }

    /// The recipe of clip `name`'s copy `k`, and the generator its noise is drawn from.
    pub fn recipe(&self, name: &str, k: usize) -> (Recipe, ChaCha8Rng) {
        let mut rng = self.rng(name, k);
        let mut u = || rng.gen_range(0.0..1.0);
        let reverb = (u() < self.reverb_share).then(|| {
            let t = self.min_rt60_s + u() * (self.max_rt60_s - self.min_rt60_s);
            (t, 10.0 * u())
        });
        let noise = (u() < self.noise_share).then(|| {
            let colour = [Colour::White, Colour::Pink, Colour::Brown][(3.0 * u()) as usize % 3];
            (
                colour,
                self.min_snr_db + u() * (self.max_snr_db - self.min_snr_db),
            )
        });
        let b = u();
        let band = if b < self.telephone_share {
            Band::Telephone
        } else if b < self.telephone_share + self.lowpass_share {
            Band::LowPass(4000.0 + 3000.0 * u())
        } else {
            Band::Full
        };
        let gain_db = self.min_gain_db + u() * (self.max_gain_db - self.min_gain_db);
        let recipe = Recipe {
            reverb,
            noise,
            band,
            gain_db,
        };
        (recipe, rng)
    }

    /// Clip `name`'s copy `k` of `audio` (16 kHz), and what it went through.
    pub fn copy(&self, name: &str, k: usize, audio: &[f32]) -> (Recipe, Vec<f32>) {
        let (recipe, mut rng) = self.recipe(name, k);
        let out = recipe.apply(audio, &mut rng);
        (recipe, out)
    }
}

impl Recipe {
    /// `audio` (16 kHz) through the room, the noise, the band and the gain; `rng` draws the
    /// room's response and the noise.
    pub fn apply(&self, audio: &[f32], rng: &mut impl Rng) -> Vec<f32> {
        let mut x: Vec<f64> = audio.iter().map(|&s| s as f64).collect();
        let level = rms(&x);
        if let Some((rt60, drr)) = self.reverb {
            x = reverberate(&x, &room(rt60, drr, rng));
            // The room changes the level; the gain below is the only change of level.
            let r = rms(&x).max(1e-12);
            x.iter_mut().for_each(|s| *s *= level / r);
        }
        if let Some((colour, snr)) = self.noise {
            let n = noise(colour, x.len(), rng);
            let scale = level * 10f64.powf(-snr / 20.0) / rms(&n).max(1e-12);
            x.iter_mut().zip(&n).for_each(|(s, v)| *s += v * scale);
        }
        band_limit(&mut x, self.band);
        let g = 10f64.powf(self.gain_db / 20.0);
        x.iter().map(|s| (s * g).clamp(-1.0, 1.0) as f32).collect()
    }
}

fn rms(x: &[f64]) -> f64 {
    (x.iter().map(|s| s * s).sum::<f64>() / x.len().max(1) as f64).sqrt()
}

/// An impulse response: the direct sound, then from 5 ms on uniform noise decaying by 60 dB
/// over `rt60` seconds, its energy `drr` dB under the direct sound's.
fn room(rt60: f64, drr: f64, rng: &mut impl Rng) -> Vec<f64> {
    let fs = SAMPLE_RATE as f64;
    let len = (rt60 * fs) as usize;
    let start = (0.005 * fs) as usize;
    let mut h = vec![0.0; len.max(start + 1)];
    h[0] = 1.0;
    for (n, v) in h.iter_mut().enumerate().skip(start) {
        *v = rng.gen_range(-1.0..1.0) * 10f64.powf(-3.0 * n as f64 / (rt60 * fs));
    }
    let tail: f64 = h[1..].iter().map(|v| v * v).sum();
    let g = (10f64.powf(-drr / 10.0) / tail.max(1e-300)).sqrt();
    h[1..].iter_mut().for_each(|v| *v *= g);
    h
}

/// `x` convolved with `h`, cut to `x`'s length (by FFT: a room's response is thousands of
/// taps long).
fn reverberate(x: &[f64], h: &[f64]) -> Vec<f64> {
    let n = (x.len() + h.len() - 1).next_power_of_two();
    let mut planner = RealFftPlanner::<f64>::new();
    let (fwd, inv) = (planner.plan_fft_forward(n), planner.plan_fft_inverse(n));
    let spectrum = |v: &[f64]| {
        let mut buf = vec![0.0; n];
        buf[..v.len()].copy_from_slice(v);
        let mut out = fwd.make_output_vec();
        fwd.process(&mut buf, &mut out)
            .expect("sizes from the plan");
        out
    };
    let (a, b) = (spectrum(x), spectrum(h));
    let mut prod: Vec<_> = a.iter().zip(&b).map(|(p, q)| p * q).collect();
    // The inverse's imaginary parts at 0 and Nyquist must be exactly zero.
    prod[0].im = 0.0;
    prod[n / 2].im = 0.0;
    let mut out = inv.make_output_vec();
    inv.process(&mut prod, &mut out)
        .expect("sizes from the plan");
    out.truncate(x.len());
    out.iter_mut().for_each(|v| *v /= n as f64);
    out
}

/// `len` samples of noise (pink by Paul Kellet's economy filter, brown by a leaky sum).
fn noise(colour: Colour, len: usize, rng: &mut impl Rng) -> Vec<f64> {
    let (mut b0, mut b1, mut b2) = (0.0, 0.0, 0.0);
    (0..len)
        .map(|_| {
            let w: f64 = rng.gen_range(-1.0..1.0);
            match colour {
                Colour::White => w,
                Colour::Pink => {
                    b0 = 0.99765 * b0 + w * 0.099_046;
                    b1 = 0.963 * b1 + w * 0.296_516_4;
                    b2 = 0.57 * b2 + w * 1.052_691_3;
                    b0 + b1 + b2 + w * 0.1848
                }
                Colour::Brown => {
                    b0 = 0.995 * b0 + w;
                    b0
                }
            }
        })
        .collect()
}

/// The Q of each biquad of a 4th-order Butterworth filter.
const BUTTERWORTH4: [f64; 2] = [0.541_196_100_146_197, 1.306_562_964_876_376_8];

/// `x` through `band`'s filters, in place.
pub fn band_limit(x: &mut [f64], band: Band) {
    let stages: Vec<(Type<f64>, f64)> = match band {
        Band::Full => return,
        Band::LowPass(hz) => vec![(Type::LowPass, hz); 2],
        Band::Telephone => vec![
            (Type::HighPass, 300.0),
            (Type::HighPass, 300.0),
            (Type::LowPass, 3400.0),
            (Type::LowPass, 3400.0),
        ],
    };
    for (i, (kind, hz)) in stages.into_iter().enumerate() {
        let q = BUTTERWORTH4[i % 2];
        // The frequencies are fixed above, all under Nyquist, and the Qs positive.
        let c = Coefficients::<f64>::from_params(kind, (SAMPLE_RATE as f64).hz(), hz.hz(), q)
            .expect("cut-offs under Nyquist");
        let mut f = DirectForm2Transposed::<f64>::new(c);
        x.iter_mut().for_each(|s| *s = f.run(*s));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sine(hz: f64, seconds: f64) -> Vec<f64> {
        let n = (seconds * SAMPLE_RATE as f64) as usize;
        (0..n)
            .map(|i| (2.0 * std::f64::consts::PI * hz * i as f64 / SAMPLE_RATE as f64).sin())
            .collect()
    }

    /// Gain (dB) of a steady sine through `band`, after the filters settle.
    fn gain_db(hz: f64, band: Band) -> f64 {
        let x = sine(hz, 1.0);
        let mut y = x.clone();
        band_limit(&mut y, band);
        let settled = x.len() / 2;
        20.0 * (rms(&y[settled..]) / rms(&x[settled..])).log10()
    }

    /// The bilinear-transform Butterworth magnitude of order `n` (the cookbook prewarps the
    /// cut-off): |H|² = 1 / (1 + (tan(πf/fs) / tan(πfc/fs))^(±2n)).
    fn butterworth_db(f: f64, fc: f64, n: i32, high: bool) -> f64 {
        let w = |x: f64| (std::f64::consts::PI * x / SAMPLE_RATE as f64).tan();
        let r = if high { w(fc) / w(f) } else { w(f) / w(fc) };
        -10.0 * (1.0 + r.powi(2 * n)).log10()
    }

    #[test]
    fn bands_follow_the_butterworth_response() {
        for hz in [100.0, 300.0, 1000.0, 3400.0, 5000.0] {
            let want = butterworth_db(hz, 300.0, 4, true) + butterworth_db(hz, 3400.0, 4, false);
            let got = gain_db(hz, Band::Telephone);
            assert!(
                (got - want).abs() < 0.2,
                "{hz} Hz: {got:.2} dB, want {want:.2}"
            );
        }
        for hz in [1000.0, 5000.0, 7000.0] {
            let (want, got) = (
                butterworth_db(hz, 5000.0, 4, false),
                gain_db(hz, Band::LowPass(5000.0)),
            );
            assert!(
                (got - want).abs() < 0.2,
                "{hz} Hz: {got:.2} dB, want {want:.2}"
            );
        }
        assert!(gain_db(6000.0, Band::Telephone) < -30.0);
    }

    #[test]
    fn noise_sits_at_its_snr() {
        let x: Vec<f32> = sine(440.0, 2.0).iter().map(|s| 0.3 * *s as f32).collect();
        for colour in [Colour::White, Colour::Pink, Colour::Brown] {
            let r = Recipe {
                reverb: None,
                noise: Some((colour, 12.0)),
                band: Band::Full,
                gain_db: 0.0,
            };
            let y = r.apply(&x, &mut ChaCha8Rng::seed_from_u64(1));
            let d: Vec<f64> = y.iter().zip(&x).map(|(a, b)| (a - b) as f64).collect();
            let xs: Vec<f64> = x.iter().map(|&s| s as f64).collect();
            let snr = 20.0 * (rms(&xs) / rms(&d)).log10();
            assert!((snr - 12.0).abs() < 0.05, "{colour:?}: {snr} dB");
        }
    }

    #[test]
    fn the_room_decays_by_60_db_over_its_rt60() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let h = room(0.5, 4.0, &mut rng);
        let fs = SAMPLE_RATE as f64;
        let energy = |t: f64| {
            let a = (t * fs) as usize;
            h[a..a + 800].iter().map(|v| v * v).sum::<f64>()
        };
        // 50 ms windows at 0.05 s and 0.30 s: 0.25 s apart is 30 dB on a 0.5 s RT60.
        let drop = 10.0 * (energy(0.05) / energy(0.30)).log10();
        assert!((drop - 30.0).abs() < 3.0, "{drop} dB");
        let tail: f64 = h[1..].iter().map(|v| v * v).sum();
        assert!((10.0 * tail.log10() + 4.0).abs() < 1e-9);
        // Convolution by FFT equals the direct sum.
        let x: Vec<f64> = (0..300).map(|i| ((i * 7) % 13) as f64 - 6.0).collect();
        let short = &h[..90];
        let y = reverberate(&x, short);
        for n in [0, 1, 50, 89, 299] {
            let direct: f64 = (0..=n.min(89)).map(|k| short[k] * x[n - k]).sum();
            assert!((y[n] - direct).abs() < 1e-9, "{n}: {} vs {direct}", y[n]);
        }
    }

    #[test]
    fn copies_are_seeded_by_name_and_index() {
        let d = Degrade {
            share: 0.5,
            ..Degrade::default()
        };
        let x: Vec<f32> = sine(200.0, 0.5).iter().map(|s| 0.2 * *s as f32).collect();
        let a = d.copy("clip", 0, &x);
        assert_eq!(a, d.copy("clip", 0, &x));
        assert_eq!(a.1.len(), x.len());
        assert_ne!(a.1, d.copy("clip", 1, &x).1);
        assert_ne!(a.1, d.copy("other", 0, &x).1);
        // Over many copies every part of the recipe is drawn.
        let recipes: Vec<Recipe> = (0..200).map(|k| d.recipe("c", k).0).collect();
        let tele = recipes.iter().filter(|r| r.band == Band::Telephone).count();
        let noisy = recipes.iter().filter(|r| r.noise.is_some()).count();
        let rooms = recipes.iter().filter(|r| r.reverb.is_some()).count();
        assert!(
            (40..=80).contains(&tele) && (95..=145).contains(&noisy),
            "{tele} {noisy}"
        );
        assert!((55..=105).contains(&rooms), "{rooms}");
        assert!(recipes.iter().all(|r| (-20.0..=6.0).contains(&r.gain_db)));
    }

    #[test]
    fn bad_settings_name_their_field() {
        let bad = |d: Degrade| d.validate().unwrap_err();
        let d = Degrade::default();
        assert!(bad(Degrade { share: 2.0, ..d }).contains("degrade.share"));
        assert!(bad(Degrade { copies: 0, ..d }).contains("degrade.copies"));
        assert!(
            bad(Degrade {
                min_snr_db: 40.0,
                ..d
            })
            .contains("snr_db")
        );
        assert!(
            bad(Degrade {
                telephone_share: 0.8,
                ..d
            })
            .contains("telephone_share")
        );
        assert!(d.validate().is_ok());
    }
}
