//! Pauses around speech for stage 2's training: a clip's audio with silence or low-level noise
//! before and after it (and the noise under the speech too), its face held at the clip's
//! first and last frames there. The corpus's rule puts the rest pose where nobody speaks; its
//! clips hold only the short silences eSpeak leaves at their edges, so without this a model
//! has never heard a long pause and moves its mouth on silence as on speech.
//!
//! Each training clip has one such copy, drawn from a seed and the clip's name (the same copy
//! on every run and machine, so its speech features are computed once and cached).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::clip::{FRAME_DIM, SAMPLES_PER_FRAME};

/// How stage 2's training items take paused copies (off in runs written before it existed).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Pauses {
    /// Share of training items that take their clip's paused copy (0: off).
    pub share: f64,
    /// Longest pause before and after the speech, each, in seconds (each is uniform in
    /// `[0, max_s]`).
    pub max_s: f64,
    /// Share of copies whose pauses are digital silence; the others carry white noise over the
    /// whole copy at a level uniform in `[min_dbfs, max_dbfs]` (RMS).
    pub silent_share: f64,
    pub min_dbfs: f64,
    pub max_dbfs: f64,
    pub seed: u64,
}

impl Default for Pauses {
    fn default() -> Self {
        Self {
            share: 0.0,
            max_s: 4.0,
            silent_share: 0.4,
            min_dbfs: -75.0,
            max_dbfs: -45.0,
            seed: 0,
        }
    }
}

/// One clip's paused copy: its audio and how many face frames were added before and after.
#[derive(Debug, Clone, PartialEq)]
pub struct PausedAudio {
    pub audio: Vec<f32>,
    pub lead: usize,
    pub trail: usize,
}

impl Pauses {
    pub fn is_off(&self) -> bool {
        self.share == 0.0
    }

    /// Checks the ranges; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let share = |name: &str, x: f64| {
            if (0.0..=1.0).contains(&x) {
                Ok(())
            } else {
                Err(format!("pauses.{name} {x}: must be a share in [0, 1]"))
            }
        };
        share("share", self.share)?;
        share("silent_share", self.silent_share)?;
        if !(0.0..=30.0).contains(&self.max_s) {
            return Err(format!("pauses.max_s {}: must be in [0, 30] s", self.max_s));
        }
        if !(self.min_dbfs <= self.max_dbfs && self.max_dbfs <= 0.0 && self.min_dbfs > -200.0) {
            return Err(format!(
                "pauses: noise levels {} to {} dBFS: need -200 < min_dbfs <= max_dbfs <= 0",
                self.min_dbfs, self.max_dbfs
            ));
        }
        Ok(())
    }

    /// Clip `name`'s paused copy of `audio` (16 kHz, a whole number of face frames long).
    pub fn pad(&self, name: &str, audio: &[f32]) -> PausedAudio {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ crate::text::fnv1a(name.as_bytes()));
        let max_frames = (self.max_s * crate::FPS as f64).round() as usize;
        let lead = rng.gen_range(0..=max_frames);
        let trail = rng.gen_range(0..=max_frames);
        let mut out = vec![0.0f32; (lead + trail) * SAMPLES_PER_FRAME + audio.len()];
        out[lead * SAMPLES_PER_FRAME..][..audio.len()].copy_from_slice(audio);
        if rng.gen_range(0.0..1.0) >= self.silent_share {
            let dbfs = rng.gen_range(self.min_dbfs..=self.max_dbfs);
            // Uniform on [−a, a] has RMS a / √3.
            let a = (10f64.powf(dbfs / 20.0) * 3f64.sqrt()) as f32;
            for x in &mut out {
                *x = (*x + rng.gen_range(-a..=a)).clamp(-1.0, 1.0);
            }
        }
        PausedAudio {
            audio: out,
            lead,
            trail,
        }
    }
}

/// `face` `(T, 103)` with its first frame repeated `lead` times before it and its last
/// `trail` times after it: the rest pose the clip starts and ends in.
pub fn pad_face(face: &[f32], lead: usize, trail: usize) -> Vec<f32> {
    let t = face.len() / FRAME_DIM;
    if t == 0 {
        return Vec::new();
    }
    let mut out = Vec::with_capacity((lead + t + trail) * FRAME_DIM);
    for _ in 0..lead {
        out.extend_from_slice(&face[..FRAME_DIM]);
    }
    out.extend_from_slice(face);
    for _ in 0..trail {
        out.extend_from_slice(&face[(t - 1) * FRAME_DIM..]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn on() -> Pauses {
        Pauses {
            share: 0.5,
            ..Pauses::default()
        }
    }

    /// The speech sits unchanged (up to the noise) between the pauses; the pauses are whole
    /// frames within `max_s`; a name gives the same copy each time, another name another.
    #[test]
    fn the_copy_holds_the_speech_between_whole_frame_pauses() {
        let speech: Vec<f32> = (0..10 * SAMPLES_PER_FRAME)
            .map(|i| 0.5 * (i as f32 * 0.05).sin())
            .collect();
        let p = on();
        let mut silent = 0;
        let mut noisy = 0;
        for k in 0..40 {
            let name = format!("clip{k}");
            let c = p.pad(&name, &speech);
            assert_eq!(c, p.pad(&name, &speech));
            assert!(c.lead <= 100 && c.trail <= 100, "{} {}", c.lead, c.trail);
            let n = (c.lead + c.trail) * SAMPLES_PER_FRAME + speech.len();
            assert_eq!(c.audio.len(), n);
            let at = c.lead * SAMPLES_PER_FRAME;
            let inner = &c.audio[at..at + speech.len()];
            let dev = inner
                .iter()
                .zip(&speech)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max);
            let pause = &c.audio[..at];
            let rms = (pause.iter().map(|x| x * x).sum::<f32>() / pause.len().max(1) as f32).sqrt();
            if dev == 0.0 {
                silent += 1;
                assert!(pause.iter().all(|&x| x == 0.0));
            } else {
                noisy += 1;
                // Uniform noise of at most -45 dBFS RMS: each sample within √3 × 5.6e-3.
                assert!(dev <= 0.0098, "{dev}");
                if pause.len() > 1000 {
                    let db = 20.0 * (rms as f64).log10();
                    assert!((-76.0..=-44.0).contains(&db), "{db} dBFS");
                }
            }
        }
        assert!(silent > 5 && noisy > 10, "{silent} silent, {noisy} noisy");
        assert_ne!(p.pad("a", &speech), p.pad("b", &speech));
    }

    #[test]
    fn the_face_rests_at_its_first_and_last_frames() {
        let face: Vec<f32> = (0..3 * FRAME_DIM).map(|i| i as f32).collect();
        let out = pad_face(&face, 2, 1);
        assert_eq!(out.len(), 6 * FRAME_DIM);
        assert_eq!(&out[..FRAME_DIM], &face[..FRAME_DIM]);
        assert_eq!(&out[FRAME_DIM..2 * FRAME_DIM], &face[..FRAME_DIM]);
        assert_eq!(&out[2 * FRAME_DIM..5 * FRAME_DIM], &face[..]);
        assert_eq!(&out[5 * FRAME_DIM..], &face[2 * FRAME_DIM..]);
        assert!(pad_face(&[], 3, 3).is_empty());
    }

    #[test]
    fn bad_settings_name_their_field() {
        let bad = Pauses {
            share: 1.5,
            ..Pauses::default()
        };
        assert!(bad.validate().unwrap_err().contains("pauses.share"));
        let bad = Pauses {
            min_dbfs: -40.0,
            ..Pauses::default()
        };
        assert!(bad.validate().unwrap_err().contains("noise levels"));
        assert!(on().validate().is_ok() && Pauses::default().is_off());
    }
}
