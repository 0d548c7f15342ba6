//! TA-MEAD-style emotion sentences (the action-unit clause removed), generated as the
//! reference does: per clip, one pattern and one word for the clip's emotion × intensity.
//!
//! Patterns: "A man feels annoyed." · "A woman shows rage." (shows / displays / expresses) ·
//! "A man is in agony." · "An angry man.". The word lists are this project's own.

use std::sync::OnceLock;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::clip::{Emotion, Gender};

/// Words for one emotion × intensity.
#[derive(Default)]
struct Words {
    /// "A man feels X." and "An X man."
    adjectives: Vec<&'static str>,
    /// "A man shows X."
    nouns: Vec<&'static str>,
    /// "A man is in X."
    states: Vec<&'static str>,
}

/// The word lists as data (`emotion level | adjectives | nouns | states`), compiled in.
const LEXICON_TEXT: &str = include_str!("lexicon.txt");

/// `[emotion][level - 1]`, parsed once from [`LEXICON_TEXT`]; neutral only has level 1.
/// The file is part of the crate, so a malformed line is a build defect that the unit tests
/// catch, not user input.
fn lexicon() -> &'static [[Words; 3]; 8] {
    static LEXICON: OnceLock<[[Words; 3]; 8]> = OnceLock::new();
    LEXICON.get_or_init(|| {
        let mut table: [[Words; 3]; 8] = Default::default();
        let lines = LEXICON_TEXT.lines().map(str::trim);
        for line in lines.filter(|l| !l.is_empty() && !l.starts_with('#')) {
            let mut fields = line.split('|').map(str::trim);
            let head = fields.next().unwrap_or_default();
            let (name, level) = head
                .split_once(' ')
                .expect("lexicon.txt: `emotion level |`");
            let emotion = Emotion::from_name(name).expect("lexicon.txt: a known emotion");
            let level: usize = level.parse().expect("lexicon.txt: a level 1-3");
            let mut list = || -> Vec<&'static str> {
                let field = fields.next().unwrap_or_default().split(',');
                field.map(str::trim).filter(|w| !w.is_empty()).collect()
            };
            let words = Words {
                adjectives: list(),
                nouns: list(),
                states: list(),
            };
            table[emotion.index()][level - 1] = words;
        }
        table
    })
}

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
        .chain(&w.nouns)
        .chain(&w.states)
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
    &lexicon()[emotion.index()][level as usize - 1]
}

/// Draws one sentence with `rng`.
pub fn sentence(gender: Gender, emotion: Emotion, level: u8, rng: &mut impl Rng) -> String {
    let w = entry(emotion, level);
    let noun = gender.noun();
    let pick =
        |rng: &mut dyn rand::RngCore, list: &[&'static str]| list[rng.gen_range(0..list.len())];
    match rng.gen_range(0..4) {
        0 => format!("A {noun} feels {}.", pick(rng, &w.adjectives)),
        1 => {
            let verb = SHOW_VERBS[rng.gen_range(0..SHOW_VERBS.len())];
            format!("A {noun} {verb} {}.", pick(rng, &w.nouns))
        }
        2 => format!("A {noun} is in {}.", pick(rng, &w.states)),
        _ => {
            let adj = pick(rng, &w.adjectives);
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
