//! The face rules of the synthetic corpus: what the model is asked to learn.
//!
//! Expression components are those of the synthetic head (`flame::synthetic::EXPRESSION_NAMES`):
//! 0 mouth open, 1 smile, 2 lip pucker, 3 lip press, 4 lip corners down, 5 brow raise,
//! 6 brow furrow, 7/8 eye close left/right, 9 cheek raise, 10 nose wrinkle, 11 upper lip
//! raise; 12–19 carry a per-subject resting bias. Parameter 100 is the jaw's opening angle
//! (radians about x).
//!
//! 1. **Visemes.** Each eSpeak phoneme maps to a target (jaw opening, mouth opening, lip
//!    rounding, bilabial closure, lip spreading); the target of the phoneme sounding at a
//!    frame's centre is that frame's target; silence is the rest pose.
//! 2. **Coarticulation.** Targets are smoothed with a Gaussian (σ = 1.2 frames, 48 ms);
//!    bilabial closure with a narrower one (σ = 0.6) so /p b m/ still close the lips.
//! 3. **Emotion × intensity.** An offset on the emotion's components, scaled 0.4 / 0.7 / 1.0
//!    for levels 1–3, ramped in over the first 0.3 s and breathing slowly (0.3 Hz, ±10 %),
//!    plus a change of articulation amplitude (happy, surprised and angry speak wider; sad
//!    narrower): happy smiles and raises cheeks; sad lowers lip corners, knits and raises
//!    brows; surprised raises brows and drops the jaw; fear raises and knits brows, lowers
//!    corners, raises the upper lip; disgusted wrinkles the nose and raises the upper lip;
//!    angry furrows, presses lips and wrinkles the nose; contempt half-smiles, presses lips
//!    and narrows one eye.
//! 4. **Subject style.** Articulation amplitude (0.8–1.2), expressiveness (0.8–1.2), a
//!    resting bias on components 12–19, a fixed shape (first 10 shape components).
//! 5. **Blinks** every 2–5 s (120 ms Gaussian on both eyelids) and small smooth noise
//!    (σ 0.02) on components 0–19. Components 20–99 stay zero.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::espeak::Phoneme;
use crate::clip::{Emotion, FRAME_DIM, SHAPE_DIM};

pub const ACTIVE_COMPONENTS: usize = 20;
const JAW: usize = 100;

/// Articulation channels a viseme sets.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Viseme {
    pub jaw: f32,
    pub open: f32,
    pub round: f32,
    pub close: f32,
    pub spread: f32,
}

const fn v(jaw: f32, open: f32, round: f32, close: f32, spread: f32) -> Viseme {
    Viseme {
        jaw,
        open,
        round,
        close,
        spread,
    }
}

/// eSpeak English phoneme mnemonic → viseme (stress marks and length marks ignored).
pub fn viseme(phoneme: &str) -> Viseme {
    let p: String = phoneme
        .chars()
        .filter(|c| !matches!(c, '\'' | ',' | ':' | ';' | '%' | '=' | '!' | '#'))
        .collect();
    match p.as_str() {
        "" | "_" | "_!" | "_|" | "||" | "|" => Viseme::default(),
        "p" | "b" | "m" => v(0.01, 0.0, 0.1, 1.0, 0.0),
        "f" | "v" => v(0.03, 0.1, 0.0, 0.5, 0.1),
        "T" | "D" => v(0.05, 0.3, 0.0, 0.0, 0.1),
        "t" | "d" | "n" | "l" | "s" | "z" | "t2" | "d2" | "n-" | "l/" | "r" | "r-" => {
            v(0.05, 0.2, 0.0, 0.0, 0.2)
        }
        "S" | "Z" | "tS" | "dZ" => v(0.05, 0.2, 0.6, 0.0, 0.0),
        "k" | "g" | "N" | "h" | "x" => v(0.07, 0.3, 0.0, 0.0, 0.0),
        "w" | "W" => v(0.03, 0.1, 1.0, 0.0, 0.0),
        "j" => v(0.04, 0.2, 0.0, 0.0, 0.6),
        "i" | "I" | "i@" | "I2" | "I#" => v(0.05, 0.3, 0.0, 0.0, 0.8),
        "e" | "E" | "eI" | "e@" | "E2" => v(0.11, 0.5, 0.0, 0.0, 0.5),
        "a" | "A" | "aI" | "aU" | "A@" | "a#" | "aa" => v(0.18, 0.8, 0.0, 0.0, 0.2),
        "V" | "@" | "3" | "@L" | "@2" | "@5" => v(0.10, 0.5, 0.0, 0.0, 0.0),
        "0" | "O" | "O@" | "OI" | "o@" => v(0.14, 0.6, 0.7, 0.0, 0.0),
        "oU" | "o" | "U" | "u" | "U@" | "u:" => v(0.07, 0.3, 1.0, 0.0, 0.0),
        _ => v(0.06, 0.3, 0.1, 0.0, 0.1),
    }
}

/// A subject's style, drawn from its seed.
#[derive(Clone, Debug, PartialEq)]
pub struct Style {
    pub amplitude: f32,
    pub expressiveness: f32,
    pub bias: [f32; 8],
    pub shape: Vec<f32>,
}

impl Style {
    pub fn draw(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut bias = [0.0; 8];
        for b in &mut bias {
            *b = rng.gen_range(-0.3..0.3);
        }
        let mut shape = vec![0.0; SHAPE_DIM];
        for s in shape.iter_mut().take(10) {
            *s = rng.gen_range(-1.5..1.5);
        }
        Self {
            amplitude: rng.gen_range(0.8..1.2),
            expressiveness: rng.gen_range(0.8..1.2),
            bias,
            shape,
        }
    }
}

/// (component, weight) offsets of an emotion at full intensity, and its articulation gain.
fn emotion_offsets(e: Emotion) -> (&'static [(usize, f32)], f32) {
    match e {
        Emotion::Neutral => (&[], 1.0),
        Emotion::Happy => (&[(1, 1.6), (9, 0.9), (5, 0.2)], 1.15),
        Emotion::Sad => (&[(4, 1.3), (5, 0.5), (6, 0.5), (7, 0.25), (8, 0.25)], 0.7),
        Emotion::Surprised => (&[(5, 1.6), (0, 0.4), (JAW, 0.05)], 1.25),
        Emotion::Fear => (&[(5, 1.0), (6, 0.7), (4, 0.5), (11, 0.4)], 1.05),
        Emotion::Disgusted => (&[(10, 1.5), (11, 1.1), (6, 0.6), (4, 0.3)], 0.9),
        Emotion::Angry => (&[(6, 1.6), (3, 0.6), (10, 0.4), (JAW, -0.01)], 1.3),
        Emotion::Contempt => (&[(1, 0.6), (3, 0.4), (7, 0.3), (6, 0.2)], 0.85),
    }
}

pub fn intensity_scale(level: u8) -> f32 {
    match level {
        1 => 0.4,
        2 => 0.7,
        _ => 1.0,
    }
}

fn gaussian_smooth(x: &[f32], sigma: f32) -> Vec<f32> {
    let r = (3.0 * sigma).ceil() as isize;
    let k: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let n = x.len() as isize;
    (0..n)
        .map(|t| {
            let (mut s, mut w) = (0.0, 0.0);
            for (j, &kj) in k.iter().enumerate() {
                let u = (t + j as isize - r).clamp(0, n - 1);
                s += kj * x[u as usize];
                w += kj;
            }
            s / w
        })
        .collect()
}

/// Per frame, the viseme targets (jaw, open, round, close, spread) of the phoneme sounding at
/// the frame's centre: five channels of `frames` values.
fn viseme_channels(phonemes: &[Phoneme], frames: usize) -> Vec<Vec<f32>> {
    let mut ch = vec![vec![0.0f32; frames]; 5];
    #[allow(clippy::needless_range_loop)]
    for t in 0..frames {
        let ms = (t as f32 + 0.5) * 40.0;
        let current = phonemes.iter().rev().find(|p| p.start_ms as f32 <= ms);
        let vis = current.map(|p| viseme(&p.name)).unwrap_or_default();
        for (c, val) in [vis.jaw, vis.open, vis.round, vis.close, vis.spread]
            .into_iter()
            .enumerate()
        {
            ch[c][t] = val;
        }
    }
    ch
}

/// Blink times in seconds: the first 0.3–2.5 s in, then every 2–5 s.
fn blink_times(rng: &mut ChaCha8Rng, frames: usize) -> Vec<f32> {
    let mut blinks = Vec::new();
    let mut next = rng.gen_range(0.3..2.5f32);
    while next < frames as f32 / 25.0 {
        blinks.push(next);
        next += rng.gen_range(2.0..5.0);
    }
    blinks
}

/// Smooth noise on each active component: white noise smoothed over 3 frames, × 0.05.
fn smooth_noise(rng: &mut ChaCha8Rng, frames: usize) -> Vec<Vec<f32>> {
    (0..ACTIVE_COMPONENTS)
        .map(|_| {
            let white: Vec<f32> = (0..frames).map(|_| rng.gen_range(-1.0..1.0f32)).collect();
            gaussian_smooth(&white, 3.0)
                .into_iter()
                .map(|v| v * 0.05)
                .collect()
        })
        .collect()
}

/// Face parameters `(frames, 103)` for an utterance with these phoneme times.
pub fn face_track(
    phonemes: &[Phoneme],
    frames: usize,
    emotion: Emotion,
    level: u8,
    style: &Style,
    seed: u64,
) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // 1. Viseme targets at frame centres.
    let ch = viseme_channels(phonemes, frames);
    // 2. Coarticulation.
    let close = gaussian_smooth(&ch[3], 0.6);
    let ch: Vec<Vec<f32>> = ch.iter().map(|c| gaussian_smooth(c, 1.2)).collect();
    let (offsets, gain) = emotion_offsets(emotion);
    let scale = intensity_scale(level) * style.expressiveness;
    let gain = 1.0 + (gain - 1.0) * intensity_scale(level);
    let amp = style.amplitude * gain;
    let mut f = vec![0.0f32; frames * FRAME_DIM];
    // Blinks, the breathing phase and (5.) the noise, drawn in this order.
    let blinks = blink_times(&mut rng, frames);
    let phase = rng.gen_range(0.0..std::f32::consts::TAU);
    let noise = smooth_noise(&mut rng, frames);
    for t in 0..frames {
        let s = t as f32 / 25.0;
        let row = &mut f[t * FRAME_DIM..(t + 1) * FRAME_DIM];
        row[JAW] = amp * ch[0][t];
        row[0] = amp * ch[1][t];
        row[2] = amp * ch[2][t];
        row[3] = close[t];
        row[1] = 0.5 * amp * ch[4][t];
        // 3. Emotion: ramp in, breathe.
        let ramp = (s / 0.3).min(1.0);
        let breathe = 1.0 + 0.1 * (std::f32::consts::TAU * 0.3 * s + phase).sin();
        for &(c, w) in offsets {
            row[c] += w * scale * ramp * breathe;
        }
        // 4. Subject bias.
        for (i, b) in style.bias.iter().enumerate() {
            row[12 + i] += b;
        }
        // 5. Blinks and noise.
        let blink: f32 = blinks
            .iter()
            .map(|&b| (-((s - b) / 0.06).powi(2)).exp())
            .sum::<f32>()
            .min(1.0);
        row[7] = (row[7] + blink).min(1.2);
        row[8] = (row[8] + blink).min(1.2);
        for (c, n) in noise.iter().enumerate() {
            row[c] += n[t];
        }
        row[3] = row[3].max(0.0);
    }
    f
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ph(name: &str, ms: u32) -> Phoneme {
        Phoneme {
            name: name.into(),
            start_ms: ms,
        }
    }

    #[test]
    fn open_vowels_open_the_jaw_and_bilabials_close_the_lips() {
        let style = Style::draw(1);
        let p = [ph("_", 0), ph("m", 200), ph("A:", 400), ph("_", 800)];
        let f = face_track(&p, 30, Emotion::Neutral, 1, &style, 2);
        let jaw = |t: usize| f[t * FRAME_DIM + JAW];
        let press = |t: usize| f[t * FRAME_DIM + 3];
        assert!(jaw(15) > 0.1, "jaw during /A:/ = {}", jaw(15));
        assert!(jaw(1) < 0.02 && jaw(25) < 0.03);
        assert!(press(7) > 0.5, "lips close for /m/: {}", press(7));
        assert!(
            f.iter()
                .skip(ACTIVE_COMPONENTS)
                .step_by(FRAME_DIM)
                .all(|&v| v == 0.0)
        );
    }

    #[test]
    fn emotions_move_their_components_with_intensity() {
        let style = Style::draw(1);
        let p = [ph("_", 0)];
        let mean = |e, l, c: usize| {
            let f = face_track(&p, 50, e, l, &style, 3);
            (20..50).map(|t| f[t * FRAME_DIM + c]).sum::<f32>() / 30.0
        };
        let base = mean(Emotion::Neutral, 1, 1);
        assert!(mean(Emotion::Happy, 1, 1) > base + 0.3);
        assert!(mean(Emotion::Happy, 3, 1) > mean(Emotion::Happy, 1, 1) + 0.5);
        assert!(mean(Emotion::Angry, 3, 6) > mean(Emotion::Neutral, 1, 6) + 1.0);
        assert!(mean(Emotion::Surprised, 2, 5) > mean(Emotion::Sad, 2, 5));
    }
}
