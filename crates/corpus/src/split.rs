//! Deterministic splits (from sorted clip names and a seed, never file-system order) and the
//! identity one-hot.

use std::collections::BTreeSet;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::clip::{ClipMeta, Emotion};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SplitKind {
    /// The reference code's clip-level random 80/10/10 (seed 42); subjects shared.
    Reference,
    /// ProbTalk3D's split by sentence over the training subjects.
    Benchmark,
}

impl std::str::FromStr for SplitKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "reference" => Ok(Self::Reference),
            "benchmark" => Ok(Self::Benchmark),
            _ => Err(format!("unknown split {s:?} (reference or benchmark)")),
        }
    }
}

/// Indices into the corpus's clip list.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Split {
    pub train: Vec<usize>,
    pub val: Vec<usize>,
    pub test: Vec<usize>,
}

pub const REFERENCE_SEED: u64 = 42;
/// ProbTalk3D trains its prediction stage on 32 subjects.
pub const BENCHMARK_SUBJECTS: usize = 32;

impl Split {
    pub fn new(kind: SplitKind, clips: &[ClipMeta], seed: u64) -> Self {
        match kind {
            SplitKind::Reference => Self::reference(clips, seed),
            SplitKind::Benchmark => Self::benchmark(clips, None),
        }
    }

    /// Clip-level 80/10/10 of the clips sorted by name, shuffled with `seed`.
    pub fn reference(clips: &[ClipMeta], seed: u64) -> Self {
        let mut order: Vec<usize> = (0..clips.len()).collect();
        order.sort_by(|&a, &b| clips[a].name.cmp(&clips[b].name));
        order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
        let n = order.len();
        let n_train = n * 8 / 10;
        let n_val = n / 10;
        let mut s = Self {
            train: order[..n_train].to_vec(),
            val: order[n_train..n_train + n_val].to_vec(),
            test: order[n_train + n_val..].to_vec(),
        };
        s.sort();
        s
    }

    /// By sentence: neutral 1–32 / 33–36 / 37–40, emotional 1–24 / 25–27 / 28–30, over the
    /// given subjects (default: the first 32 subject ids in sorted order).
    pub fn benchmark(clips: &[ClipMeta], subjects: Option<&[String]>) -> Self {
        let chosen: BTreeSet<String> = match subjects {
            Some(list) => list.iter().cloned().collect(),
            None => clips
                .iter()
                .map(|c| c.subject.clone())
                .collect::<BTreeSet<_>>()
                .into_iter()
                .take(BENCHMARK_SUBJECTS)
                .collect(),
        };
        let mut s = Self::default();
        for (i, c) in clips.iter().enumerate() {
            if !chosen.contains(&c.subject) {
                continue;
            }
            let (train_max, val_max, test_max) = if c.emotion == Emotion::Neutral {
                (32, 36, 40)
            } else {
                (24, 27, 30)
            };
            match c.sentence {
                1.. if c.sentence <= train_max => s.train.push(i),
                _ if c.sentence <= val_max => s.val.push(i),
                _ if c.sentence <= test_max => s.test.push(i),
                _ => {}
            }
        }
        s.sort();
        s
    }

    fn sort(&mut self) {
        self.train.sort_unstable();
        self.val.sort_unstable();
        self.test.sort_unstable();
    }
}

/// One-hot over the training subjects (sorted); an unseen subject is the zero vector.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Identity {
    pub subjects: Vec<String>,
}

impl Identity {
    pub fn from_clips<'a>(clips: impl IntoIterator<Item = &'a ClipMeta>) -> Self {
        let set: BTreeSet<String> = clips.into_iter().map(|c| c.subject.clone()).collect();
        Self {
            subjects: set.into_iter().collect(),
        }
    }

    pub fn len(&self) -> usize {
        self.subjects.len()
    }

    pub fn is_empty(&self) -> bool {
        self.subjects.is_empty()
    }

    pub fn index(&self, subject: &str) -> Option<usize> {
        self.subjects
            .binary_search_by(|s| s.as_str().cmp(subject))
            .ok()
    }

    pub fn one_hot(&self, subject: &str) -> Vec<f32> {
        let mut v = vec![0.0; self.subjects.len()];
        if let Some(i) = self.index(subject) {
            v[i] = 1.0;
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clip::Gender;

    fn meta(subject: &str, emotion: Emotion, level: u8, sentence: u32) -> ClipMeta {
        ClipMeta {
            name: ClipMeta::clip_name(subject, emotion, level, &format!("{sentence:03}")),
            subject: subject.into(),
            gender: Gender::from_subject(subject).unwrap(),
            emotion,
            intensity: level,
            sentence,
            frames: 10,
            source_face: None,
            source_audio: None,
            transcript: None,
        }
    }

    fn corpus() -> Vec<ClipMeta> {
        let mut v = Vec::new();
        for s in ["M003", "W009", "M005"] {
            for n in 1..=40 {
                v.push(meta(s, Emotion::Neutral, 1, n));
            }
            for n in 1..=30 {
                v.push(meta(s, Emotion::Angry, 2, n));
            }
        }
        v
    }

    #[test]
    fn reference_split_is_deterministic_disjoint_and_complete() {
        let clips = corpus();
        let a = Split::reference(&clips, REFERENCE_SEED);
        let mut shuffled = clips.clone();
        shuffled.reverse();
        let b = Split::reference(&shuffled, REFERENCE_SEED);
        // Same clips by name regardless of listing order.
        let names = |s: &[usize], c: &[ClipMeta]| {
            let mut v: Vec<String> = s.iter().map(|&i| c[i].name.clone()).collect();
            v.sort();
            v
        };
        assert_eq!(names(&a.test, &clips), names(&b.test, &shuffled));
        assert_eq!(a.train.len(), 168);
        assert_eq!(a.val.len(), 21);
        assert_eq!(a.test.len(), 21);
        let all: BTreeSet<usize> = a
            .train
            .iter()
            .chain(&a.val)
            .chain(&a.test)
            .copied()
            .collect();
        assert_eq!(all.len(), clips.len());
        assert_ne!(a, Split::reference(&clips, 7));
    }

    #[test]
    fn benchmark_split_by_sentence() {
        let clips = corpus();
        let s = Split::benchmark(&clips, Some(&["M003".into(), "W009".into()]));
        assert_eq!(s.train.len(), 2 * (32 + 24));
        assert_eq!(s.val.len(), 2 * (4 + 3));
        assert_eq!(s.test.len(), 2 * (4 + 3));
        for &i in &s.test {
            let c = &clips[i];
            assert!(c.subject != "M005");
            assert!(if c.emotion == Emotion::Neutral {
                c.sentence >= 37
            } else {
                c.sentence >= 28
            });
        }
    }

    #[test]
    fn identity_one_hot_and_unseen_subject() {
        let clips = corpus();
        let id = Identity::from_clips(&clips);
        assert_eq!(id.subjects, vec!["M003", "M005", "W009"]);
        assert_eq!(id.one_hot("M005"), vec![0.0, 1.0, 0.0]);
        assert_eq!(id.one_hot("W040"), vec![0.0; 3]);
    }
}
