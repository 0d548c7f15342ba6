//! TA-MEAD-style emotion sentences (the action-unit clause removed), generated as the
//! reference does: per clip, one pattern and one word for the clip's emotion × intensity.
//!
//! Patterns: "A man feels annoyed." · "A woman shows rage." (shows / displays / expresses) ·
//! "A man is in agony." · "An angry man.". The word lists are this project's own.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::clip::{Emotion, Gender};

/// Words for one emotion × intensity.
struct Words {
    /// "A man feels X." and "An X man."
    adjectives: &'static [&'static str],
    /// "A man shows X."
    nouns: &'static [&'static str],
    /// "A man is in X."
    states: &'static [&'static str],
}

const fn w(
    adjectives: &'static [&'static str],
    nouns: &'static [&'static str],
    states: &'static [&'static str],
) -> Words {
    Words {
        adjectives,
        nouns,
        states,
    }
}

/// `[emotion][level - 1]`; neutral only has level 1.
const LEXICON: [[Words; 3]; 8] = [
    [
        w(
            &[
                "calm",
                "impassive",
                "expressionless",
                "composed",
                "indifferent",
            ],
            &["composure", "no emotion", "a blank expression"],
            &["a calm state", "a neutral mood"],
        ),
        w(&[], &[], &[]),
        w(&[], &[], &[]),
    ],
    [
        w(
            &["content", "pleased", "cheerful"],
            &["contentment", "mild pleasure", "a faint smile"],
            &["good spirits", "a pleasant mood"],
        ),
        w(
            &["happy", "glad", "joyful"],
            &["happiness", "joy", "delight"],
            &["a good mood", "high spirits"],
        ),
        w(
            &["elated", "overjoyed", "ecstatic", "euphoric"],
            &["elation", "euphoria", "great joy"],
            &["ecstasy", "raptures"],
        ),
    ],
    [
        w(
            &["wistful", "downcast", "glum"],
            &["mild sadness", "melancholy", "gloom"],
            &["low spirits", "a gloomy mood"],
        ),
        w(
            &["sad", "unhappy", "sorrowful"],
            &["sadness", "sorrow", "grief"],
            &["sorrow", "mourning"],
        ),
        w(
            &["heartbroken", "devastated", "grief-stricken", "despairing"],
            &["despair", "anguish", "deep grief"],
            &["agony", "despair", "anguish"],
        ),
    ],
    [
        w(
            &["curious", "puzzled", "intrigued"],
            &["mild surprise", "curiosity", "interest"],
            &["wonder", "a curious mood"],
        ),
        w(
            &["surprised", "startled", "astonished"],
            &["surprise", "astonishment", "disbelief"],
            &["disbelief", "surprise"],
        ),
        w(
            &["astounded", "stunned", "flabbergasted", "dumbfounded"],
            &["amazement", "utter shock", "stupefaction"],
            &["shock", "awe"],
        ),
    ],
    [
        w(
            &["uneasy", "nervous", "apprehensive"],
            &["unease", "nervousness", "apprehension"],
            &["a state of unease", "a nervous mood"],
        ),
        w(
            &["afraid", "scared", "frightened", "anxious"],
            &["fear", "anxiety", "fright"],
            &["fear", "distress"],
        ),
        w(
            &["terrified", "petrified", "horrified", "panicked"],
            &["terror", "panic", "horror"],
            &["terror", "a panic"],
        ),
    ],
    [
        w(
            &["displeased", "averse", "unimpressed"],
            &["distaste", "mild aversion", "dislike"],
            &["a state of distaste"],
        ),
        w(
            &["disgusted", "repulsed", "grossed out"],
            &["disgust", "aversion", "revulsion"],
            &["disgust", "a state of disgust"],
        ),
        w(
            &["revolted", "nauseated", "sickened", "appalled"],
            &["revulsion", "loathing", "abhorrence"],
            &["a state of revulsion", "utter disgust"],
        ),
    ],
    [
        w(
            &["annoyed", "irritated", "bothered", "peeved"],
            &["annoyance", "irritation", "mild anger"],
            &["a bad mood", "a huff"],
        ),
        w(
            &["angry", "mad", "cross", "indignant"],
            &["anger", "indignation", "hostility"],
            &["a temper", "a bad temper"],
        ),
        w(
            &["furious", "enraged", "livid", "irate"],
            &["rage", "fury", "wrath"],
            &["a rage", "a fury", "a fit of rage"],
        ),
    ],
    [
        w(
            &["dismissive", "skeptical", "unmoved"],
            &["mild disdain", "skepticism", "doubt"],
            &["doubt", "a dismissive mood"],
        ),
        w(
            &["contemptuous", "disdainful", "scornful"],
            &["contempt", "disdain", "scorn"],
            &["a scornful mood", "a contemptuous mood"],
        ),
        w(
            &["condescending", "derisive", "supercilious", "sneering"],
            &["utter contempt", "derision", "deep scorn"],
            &["a state of utter contempt"],
        ),
    ],
];

const SHOW_VERBS: [&str; 3] = ["shows", "displays", "expresses"];

fn article(word: &str) -> &'static str {
    match word.chars().next() {
        Some('a' | 'e' | 'i' | 'o' | 'u' | 'A' | 'E' | 'I' | 'O' | 'U') => "An",
        _ => "A",
    }
}

/// Every word the generator can use for an emotion × intensity (for coverage checks).
pub fn words(emotion: Emotion, level: u8) -> Vec<&'static str> {
    let w = entry(emotion, level);
    let mut all: Vec<&'static str> = w
        .adjectives
        .iter()
        .chain(w.nouns)
        .chain(w.states)
        .copied()
        .collect();
    all.sort_unstable();
    all.dedup();
    all
}

fn entry(emotion: Emotion, level: u8) -> &'static Words {
    let level = if emotion == Emotion::Neutral {
        1
    } else {
        level.clamp(1, 3)
    };
    &LEXICON[emotion.index()][level as usize - 1]
}

/// Draws one sentence with `rng`.
pub fn sentence(gender: Gender, emotion: Emotion, level: u8, rng: &mut impl Rng) -> String {
    let w = entry(emotion, level);
    let noun = gender.noun();
    let pick =
        |rng: &mut dyn rand::RngCore, list: &[&'static str]| list[rng.gen_range(0..list.len())];
    match rng.gen_range(0..4) {
        0 => format!("A {noun} feels {}.", pick(rng, w.adjectives)),
        1 => {
            let verb = SHOW_VERBS[rng.gen_range(0..SHOW_VERBS.len())];
            format!("A {noun} {verb} {}.", pick(rng, w.nouns))
        }
        2 => format!("A {noun} is in {}.", pick(rng, w.states)),
        _ => {
            let adj = pick(rng, w.adjectives);
            format!("{} {adj} {noun}.", article(adj))
        }
    }
}

/// Deterministic sentences: the same (seed, clip, epoch) always gives the same sentence.
#[derive(Clone, Copy, Debug)]
pub struct TextGenerator {
    pub seed: u64,
    /// Draw a fresh sentence every epoch (as the reference does) instead of one per clip.
    pub per_epoch: bool,
}

impl TextGenerator {
    pub fn new(seed: u64, per_epoch: bool) -> Self {
        Self { seed, per_epoch }
    }

    pub fn for_clip(
        &self,
        clip_name: &str,
        gender: Gender,
        emotion: Emotion,
        level: u8,
        epoch: u64,
    ) -> String {
        let epoch = if self.per_epoch { epoch } else { 0 };
        let key = fnv1a(clip_name.as_bytes())
            ^ self.seed.rotate_left(17)
            ^ epoch.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let mut rng = ChaCha8Rng::seed_from_u64(key);
        sentence(gender, emotion, level, &mut rng)
    }
}

/// Stable 64-bit FNV-1a (std's hasher is not guaranteed stable across releases).
pub use formats::fnv1a;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_emotion_and_level_has_words_for_every_pattern() {
        for e in Emotion::ALL {
            for l in e.levels() {
                let w = entry(e, l);
                assert!(w.adjectives.len() >= 3, "{e} {l}");
                assert!(w.nouns.len() >= 3, "{e} {l}");
                assert!(!w.states.is_empty(), "{e} {l}");
            }
        }
    }

    #[test]
    fn sentences_follow_the_patterns_and_cover_all_words() {
        let g = TextGenerator::new(3, true);
        for e in Emotion::ALL {
            for l in e.levels() {
                let mut seen = std::collections::HashSet::new();
                for epoch in 0..400 {
                    let s = g.for_clip("W011_front_x_level1_001", Gender::Female, e, l, epoch);
                    assert!(s.ends_with('.') && s.contains("woman"), "{s}");
                    assert!(s.starts_with("A ") || s.starts_with("An "), "{s}");
                    for word in words(e, l) {
                        if s.contains(word) {
                            seen.insert(word);
                        }
                    }
                }
                assert_eq!(seen.len(), words(e, l).len(), "{e} level {l}: {seen:?}");
            }
        }
        assert_eq!(article("angry"), "An");
        assert_eq!(article("furious"), "A");
    }

    #[test]
    fn deterministic_per_clip_and_fresh_per_epoch_on_request() {
        let fixed = TextGenerator::new(1, false);
        let a = fixed.for_clip("M003_x", Gender::Male, Emotion::Angry, 3, 0);
        assert_eq!(
            a,
            fixed.for_clip("M003_x", Gender::Male, Emotion::Angry, 3, 5)
        );
        let fresh = TextGenerator::new(1, true);
        let all: std::collections::HashSet<_> = (0..20)
            .map(|e| fresh.for_clip("M003_x", Gender::Male, Emotion::Angry, 3, e))
            .collect();
        assert!(all.len() > 3);
        assert_eq!(
            fresh.for_clip("M003_x", Gender::Male, Emotion::Angry, 3, 7),
            fresh.for_clip("M003_x", Gender::Male, Emotion::Angry, 3, 7)
        );
    }
}
