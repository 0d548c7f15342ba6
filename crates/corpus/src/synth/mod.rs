//! The synthetic emotional talking corpus — the embedded default. **Synthetic**: real
//! (machine) speech, rule-generated faces; numbers measured on it are not paper numbers.
//!
//! Speech comes from libespeak-ng ([`espeak`]) speaking Harvard sentences (public domain,
//! IEEE 1969), one voice variant per subject and one prosody per emotion × intensity. Faces
//! follow the phoneme timing eSpeak reports, with the rules in [`face`].

pub mod espeak;
pub mod face;

use std::path::Path;

use indicatif::{ProgressBar, ProgressStyle};

use crate::CorpusError;
use crate::clip::{Clip, ClipMeta, Emotion, Gender, SAMPLE_RATE, SAMPLES_PER_FRAME};
use crate::store::{self, Index};
use crate::text::fnv1a;
use espeak::{Espeak, Voice};

/// Where the shipped copy lives, relative to the repository root.
pub const DEFAULT_DIR: &str = "data/synthetic_talking_corpus";
pub const DESCRIPTION: &str = "SYNTHETIC talking corpus: espeak-ng speech (Harvard sentences), rule-based \
faces on the synthetic FLAME-layout head (see corpus::synth::face). Not 3DMEAD; not comparable with published numbers.";

/// Harvard sentences, lists 1–3.
pub const SENTENCES: [&str; 30] = [
    "The birch canoe slid on the smooth planks.",
    "Glue the sheet to the dark blue background.",
    "It's easy to tell the depth of a well.",
    "These days a chicken leg is a rare dish.",
    "Rice is often served in round bowls.",
    "The juice of lemons makes fine punch.",
    "The box was thrown beside the parked truck.",
    "The hogs were fed chopped corn and garbage.",
    "Four hours of steady work faced us.",
    "A large size in stockings is hard to sell.",
    "The boy was there when the sun rose.",
    "A rod is used to catch pink salmon.",
    "The source of the huge river is the clear spring.",
    "Kick the ball straight and follow through.",
    "Help the woman get back to her feet.",
    "A pot of tea helps to pass the evening.",
    "Smoky fires lack flame and heat.",
    "The soft cushion broke the man's fall.",
    "The salt breeze came across from the sea.",
    "The girl at the booth sold fifty bonds.",
    "A wisp of cloud hung in the blue air.",
    "A pound of sugar costs more than eggs.",
    "The fin was sharp and cut the clear water.",
    "The play seems dull and quite stupid.",
    "Bail the boat to stop it from sinking.",
    "The term ended in late June that year.",
    "A tusk is used to make costly gifts.",
    "Ten pins were set in order.",
    "The bill was paid every third week.",
    "Oak is strong and also gives shade.",
];

const MALE_VOICES: [&str; 4] = ["en+m1", "en+m3", "en+m7", "en+m2"];
const FEMALE_VOICES: [&str; 4] = ["en+f1", "en+f2", "en+f4", "en+f3"];

#[derive(Clone, Debug, PartialEq)]
pub struct SynthConfig {
    /// Subjects, alternating men and women (ids MS01, WS01, MS02, …).
    pub subjects: usize,
    /// Sentences per emotion × intensity.
    pub sentences: usize,
    pub seed: u64,
    pub quiet: bool,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            subjects: 6,
            sentences: 2,
            seed: 7,
            quiet: false,
        }
    }
}

/// Subject ids: `MS01`, `WS01`, `MS02`, … ("S" marks them synthetic).
pub fn subject_ids(n: usize) -> Vec<String> {
    (0..n)
        .map(|i| {
            let g = if i % 2 == 0 { 'M' } else { 'W' };
            format!("{g}S{:02}", i / 2 + 1)
        })
        .collect()
}

/// eSpeak voice and prosody for a subject speaking with an emotion.
pub fn voice(subject_index: usize, gender: Gender, emotion: Emotion, level: u8) -> Voice {
    let names = match gender {
        Gender::Male => MALE_VOICES,
        Gender::Female => FEMALE_VOICES,
    };
    let k = face::intensity_scale(level);
    // (rate, pitch, range, volume) change at full intensity.
    let (dr, dp, dg, dv) = match emotion {
        Emotion::Neutral => (0.0, 0.0, 0.0, 0.0),
        Emotion::Happy => (20.0, 12.0, 25.0, 10.0),
        Emotion::Sad => (-40.0, -12.0, -25.0, -25.0),
        Emotion::Surprised => (10.0, 20.0, 35.0, 15.0),
        Emotion::Fear => (35.0, 15.0, -10.0, -10.0),
        Emotion::Disgusted => (-20.0, -8.0, 10.0, 0.0),
        Emotion::Angry => (25.0, -5.0, 30.0, 40.0),
        Emotion::Contempt => (-25.0, -6.0, -15.0, -5.0),
    };
    let base_pitch = 40 + (subject_index as i32 * 7) % 21;
    Voice {
        name: names[(subject_index / 2) % names.len()].into(),
        rate: (175.0 + dr * k) as i32,
        pitch: (base_pitch as f32 + dp * k).clamp(0.0, 100.0) as i32,
        range: (50.0 + dg * k).clamp(0.0, 100.0) as i32,
        volume: (100.0 + dv * k).clamp(10.0, 200.0) as i32,
    }
}

/// The clips the configuration asks for, without audio or faces.
pub fn plan(config: &SynthConfig) -> Vec<(usize, ClipMeta)> {
    let mut out = Vec::new();
    for (si, subject) in subject_ids(config.subjects).iter().enumerate() {
        let gender = Gender::from_subject(subject).expect("M/W ids");
        let mut condition = 0usize;
        for emotion in Emotion::ALL {
            for level in emotion.levels() {
                for k in 1..=config.sentences {
                    let text = SENTENCES[(condition * config.sentences + k - 1) % SENTENCES.len()];
                    out.push((
                        si,
                        ClipMeta {
                            name: ClipMeta::clip_name(subject, emotion, level, &format!("{k:03}")),
                            subject: subject.clone(),
                            gender,
                            emotion,
                            intensity: level,
                            sentence: k as u32,
                            frames: 0,
                            source_face: Some("synthetic: corpus::synth::face rules".into()),
                            source_audio: Some(format!(
                                "synthetic: espeak-ng {}",
                                voice(si, gender, emotion, level).name
                            )),
                            transcript: Some(text.into()),
                        },
                    ));
                }
                condition += 1;
            }
        }
    }
    out
}

/// Synthesises one clip.
pub fn synth_clip(
    espeak: &Espeak,
    subject_index: usize,
    mut meta: ClipMeta,
    seed: u64,
) -> Result<Clip, CorpusError> {
    let text = meta.transcript.clone().unwrap_or_default();
    let v = voice(subject_index, meta.gender, meta.emotion, meta.intensity);
    let utt = espeak
        .speak(&text, &v)
        .map_err(|e| CorpusError::Synth(format!("{}: {e}", meta.name)))?;
    let raw: Vec<f32> = utt.samples.iter().map(|&s| s as f32 / 32768.0).collect();
    let mut audio =
        speech::resample(&raw, utt.sample_rate, SAMPLE_RATE).map_err(CorpusError::Audio)?;
    let frames = audio.len().div_ceil(SAMPLES_PER_FRAME).max(1);
    audio.resize(frames * SAMPLES_PER_FRAME, 0.0);
    let style = face::Style::draw(seed ^ fnv1a(meta.subject.as_bytes()));
    let face = face::face_track(
        &utt.phonemes,
        frames,
        meta.emotion,
        meta.intensity,
        &style,
        seed ^ fnv1a(meta.name.as_bytes()),
    );
    meta.frames = frames;
    Ok(Clip {
        meta,
        face,
        shape: style.shape,
        audio,
    })
}

/// Generates the corpus into `out` (clips already there are kept) and writes its index.
pub fn generate(out: &Path, config: &SynthConfig) -> Result<Index, CorpusError> {
    let espeak = Espeak::new().map_err(|e| CorpusError::Synth(e.to_string()))?;
    let plan = plan(config);
    let bar = if config.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(plan.len() as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("synthesising {bar:40} {pos}/{len} clips {eta}")
            .expect("template"),
    );
    std::fs::create_dir_all(out).map_err(|e| CorpusError::io(out, e))?;
    for (si, meta) in plan {
        if !store::is_prepared(out, &meta.name) {
            let clip = synth_clip(&espeak, si, meta, config.seed)?;
            store::write_clip(out, &clip)?;
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    store::write_index(out, true, DESCRIPTION)
}
