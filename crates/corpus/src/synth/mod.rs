//! The synthetic emotional talking corpus — the embedded default. **Synthetic**: real
//! (machine) speech, rule-generated faces; numbers measured on it are not paper numbers.
//!
//! Speech comes from libespeak-ng ([`espeak`]) speaking Harvard sentences (public domain,
//! IEEE 1969), one voice variant per subject and one prosody per emotion × intensity. Faces
//! follow the phoneme timing eSpeak reports, with the rules in [`face`].

pub mod espeak;
pub mod face;

use std::path::Path;

use crate::CorpusError;
use crate::clip::{Clip, ClipMeta, Emotion, Gender, SAMPLE_RATE, SAMPLES_PER_FRAME};
use crate::store::{self, Index, SentenceSplit};
use crate::text::fnv1a;
use espeak::{Espeak, Voice};

/// Where the shipped copy lives, relative to the repository root.
pub const DEFAULT_DIR: &str = "data/synthetic_talking_corpus";
pub const DESCRIPTION: &str = "SYNTHETIC talking corpus: espeak-ng speech (Harvard sentences), rule-based \
faces on the synthetic FLAME-layout head (see corpus::synth::face). Not 3DMEAD; not comparable with published numbers.";

/// Harvard sentences, lists 1–6: ids 1–42 train, 43–50 validation, 51–60 test
/// ([`DEFAULT_SPLIT`]).
pub const SENTENCES: [&str; 60] = [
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
    "A king ruled the state in the early days.",
    "The ship was torn apart on the sharp reef.",
    "Sickness kept him home the third week.",
    "The wide road shimmered in the hot sun.",
    "The lazy cow lay in the cool grass.",
    "Lift the square stone over the fence.",
    "The rope will bind the seven books at once.",
    "Hop over the fence and plunge in.",
    "The friendly gang left the drug store.",
    "Mesh wire keeps chicks inside.",
    "The frosty air passed through the coat.",
    "The crooked maze failed to fool the mouse.",
    "Adding fast leads to wrong sums.",
    "The show was a flop from the very start.",
    "A saw is a tool used for making boards.",
    "The wagon moved on well oiled wheels.",
    "March the soldiers past the next hill.",
    "A cup of sugar makes sweet fudge.",
    "Place a rosebush near the porch steps.",
    "Both lost their lives in the raging storm.",
    "We talked of the side show in the circus.",
    "Use a pencil to write the first draft.",
    "He ran half way to the hardware store.",
    "The clock struck to mark the third period.",
    "A small creek cut across the field.",
    "Cars and busses stalled in snow drifts.",
    "The set of china hit the floor with a crash.",
    "This is a grand season for hikes on the road.",
    "The dune rose from the edge of the water.",
    "Those words were the cue for the actor to leave.",
];

/// Sentence ids of the shipped corpus's sentence-disjoint split.
pub const DEFAULT_SPLIT: (u32, u32, u32) = (42, 8, 10);

const MALE_VOICES: [&str; 4] = ["en+m1", "en+m3", "en+m7", "en+m2"];
const FEMALE_VOICES: [&str; 4] = ["en+f1", "en+f2", "en+f4", "en+f3"];

#[derive(Clone, Debug, PartialEq)]
pub struct SynthConfig {
    /// Training subjects, alternating men and women (ids MS01, WS01, MS02, …).
    pub subjects: usize,
    /// Further subjects (the next ids; with at most 6 training subjects their eSpeak voices
    /// are ones no training subject uses) whose clips are only tested on: the unseen-voice
    /// test. Each speaks one test sentence per
    /// emotion × intensity.
    pub held_out: usize,
    /// Sentences per training subject and emotion × intensity.
    pub sentences: usize,
    /// What is spoken: `None` is [`SENTENCES`] with [`DEFAULT_SPLIT`]; a list (e.g. from
    /// `corpus synth --sentence-file`) is split by line order, 80 / 10 / 10.
    pub sentence_list: Option<Vec<String>>,
    pub seed: u64,
    pub quiet: bool,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            subjects: 6,
            held_out: 1,
            sentences: 2,
            sentence_list: None,
            seed: 7,
            quiet: false,
        }
    }
}

impl SynthConfig {
    /// The sentences (id `i + 1` is `list[i]`) and their split into id ranges.
    pub fn sentence_pool(&self) -> Result<(Vec<String>, SentenceSplit), CorpusError> {
        match &self.sentence_list {
            None => {
                let (a, b, c) = DEFAULT_SPLIT;
                Ok((
                    SENTENCES.iter().map(|s| s.to_string()).collect(),
                    SentenceSplit::consecutive(a, b, c),
                ))
            }
            Some(list) => {
                let n = list.len();
                if n < 3 {
                    return Err(CorpusError::Synth(format!(
                        "{n} sentence(s): at least 3 are needed (train, validation, test)"
                    )));
                }
                if let Some(i) = list.iter().position(|s| s.trim().is_empty()) {
                    return Err(CorpusError::Synth(format!("sentence {} is empty", i + 1)));
                }
                let test = (n / 10).max(1);
                let val = (n / 10).max(1);
                let split =
                    SentenceSplit::consecutive((n - test - val) as u32, val as u32, test as u32);
                Ok((list.clone(), split))
            }
        }
    }
}

/// Which part a training subject's slot belongs to: of every ten consecutive (condition,
/// sentence) slots one is a test and one a validation slot, shifted per subject so that every
/// condition is tested for some subjects.
fn part_of(subject_index: usize, slot: usize) -> Part {
    match (slot + 3 * subject_index) % 10 {
        0 => Part::Test,
        5 => Part::Val,
        _ => Part::Train,
    }
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Part {
    Train,
    Val,
    Test,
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

/// The clips the configuration asks for, without audio or faces. A clip's `sentence` is the
/// id of its text in the sentence pool, so the id ranges of the split are sentence-disjoint.
pub fn plan(config: &SynthConfig) -> Result<Vec<(usize, ClipMeta)>, CorpusError> {
    let (pool, split) = config.sentence_pool()?;
    let range = |r: [u32; 2]| (r[0]..=r[1]).collect::<Vec<u32>>();
    let parts = [range(split.train), range(split.val), range(split.test)];
    let ids = subject_ids(config.subjects + config.held_out);
    let mut out = Vec::new();
    for (si, subject) in ids.iter().enumerate() {
        let gender = Gender::from_subject(subject).expect("M/W ids");
        let held_out = si >= config.subjects;
        // Each part's sentences are taken in turn, from a per-subject offset.
        let mut taken = [0usize; 3];
        let mut slot = 0usize;
        for emotion in Emotion::ALL {
            for level in emotion.levels() {
                let per_condition = if held_out { 1 } else { config.sentences };
                for _ in 0..per_condition {
                    let part = if held_out {
                        Part::Test
                    } else {
                        part_of(si, slot)
                    };
                    slot += 1;
                    let p = part as usize;
                    let id = parts[p][(si * 7 + taken[p]) % parts[p].len()];
                    taken[p] += 1;
                    let text = &pool[id as usize - 1];
                    out.push((
                        si,
                        ClipMeta {
                            name: ClipMeta::clip_name(subject, emotion, level, &format!("{id:03}")),
                            subject: subject.clone(),
                            gender,
                            emotion,
                            intensity: level,
                            sentence: id,
                            frames: 0,
                            source_face: Some("synthetic: corpus::synth::face rules".into()),
                            source_audio: Some(format!(
                                "synthetic: espeak-ng {}",
                                voice(si, gender, emotion, level).name
                            )),
                            transcript: Some(text.clone()),
                        },
                    ));
                }
            }
        }
    }
    let mut names: Vec<&str> = out.iter().map(|(_, m)| m.name.as_str()).collect();
    names.sort_unstable();
    if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
        return Err(CorpusError::Synth(format!(
            "clip {} would be made twice: use fewer sentences per condition or more sentences",
            w[0]
        )));
    }
    Ok(out)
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
        audio::resample(&raw, utt.sample_rate, SAMPLE_RATE).map_err(CorpusError::Audio)?;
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
    let (_, split) = config.sentence_pool()?;
    let plan = plan(config)?;
    let bar = crate::clip_bar("synthesising", plan.len(), config.quiet);
    std::fs::create_dir_all(out).map_err(|e| CorpusError::io(out, e))?;
    for (si, meta) in plan {
        if !store::is_prepared(out, &meta.name) {
            let clip = synth_clip(&espeak, si, meta, config.seed)?;
            store::write_clip(out, &clip)?;
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let held_out = subject_ids(config.subjects + config.held_out)[config.subjects..].to_vec();
    store::write_index_with(out, true, DESCRIPTION, Some(split), held_out)
}
