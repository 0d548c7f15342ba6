//! Deterministic splits (from sorted clip names and a seed, never file-system order) and the
//! identity one-hot.

use std::collections::BTreeSet;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::clip::{ClipMeta, Emotion};
use crate::store::{Index, SentenceSplit};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SplitKind {
    /// The reference code's clip-level random 80/10/10 (seed 42); subjects shared.
    Reference,
    /// ProbTalk3D's split by sentence over the training subjects (MEAD's sentence numbers).
    Benchmark,
    /// Sentence-disjoint by the id ranges the corpus records (the shipped synthetic corpus):
    /// no test sentence is ever trained on; held-out subjects form the unseen-voice test.
    Sentence,
}

impl SplitKind {
    pub fn name(self) -> &'static str {
        match self {
            Self::Reference => "reference",
            Self::Benchmark => "benchmark",
            Self::Sentence => "sentence",
        }
    }
}

impl std::str::FromStr for SplitKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "reference" => Ok(Self::Reference),
            "benchmark" => Ok(Self::Benchmark),
            "sentence" => Ok(Self::Sentence),
            _ => Err(format!(
                "unknown split {s:?} (reference, benchmark or sentence)"
            )),
        }
    }
}

/// Indices into the corpus's clip list.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Split {
    pub train: Vec<usize>,
    pub val: Vec<usize>,
    pub test: Vec<usize>,
    /// Test clips of subjects never trained on (the sentence split's unseen-voice test).
    #[serde(default)]
    pub unseen: Vec<usize>,
}

pub const REFERENCE_SEED: u64 = 42;
/// ProbTalk3D trains its prediction stage on 32 subjects.
pub const BENCHMARK_SUBJECTS: usize = 32;

impl Split {
    /// The split of `clips` of a corpus `index` (which holds the sentence ranges and held-out
    /// subjects the `sentence` split needs).
    pub fn new(
        kind: SplitKind,
        clips: &[ClipMeta],
        index: &Index,
        seed: u64,
    ) -> Result<Self, String> {
        match kind {
            SplitKind::Reference => Ok(Self::reference(clips, seed)),
            SplitKind::Benchmark => Ok(Self::benchmark(clips, None)),
            SplitKind::Sentence => {
                let ranges = index.sentence_split.as_ref().ok_or(
                    "the corpus records no sentence ranges (made before the sentence split, or \
                     not synthetic): use --split reference or benchmark",
                )?;
                Ok(Self::sentence(clips, ranges, &index.held_out_subjects))
            }
        }
    }

    /// Sentence-disjoint: a clip's part is the range its sentence id falls in; held-out
    /// subjects' test-range clips go to `unseen`, their other clips nowhere.
    pub fn sentence(clips: &[ClipMeta], ranges: &SentenceSplit, held_out: &[String]) -> Self {
        let within = |r: [u32; 2], id: u32| r[0] <= id && id <= r[1];
        let mut s = Self::default();
        for (i, c) in clips.iter().enumerate() {
            let unseen = held_out.contains(&c.subject);
            let part = if within(ranges.test, c.sentence) {
                if unseen { &mut s.unseen } else { &mut s.test }
            } else if unseen {
                continue;
            } else if within(ranges.val, c.sentence) {
                &mut s.val
            } else if within(ranges.train, c.sentence) {
                &mut s.train
            } else {
                continue;
            };
            part.push(i);
        }
        s.sort();
        s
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
            unseen: Vec::new(),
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
        self.unseen.sort_unstable();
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
    fn sentence_split_is_disjoint_by_sentence_and_holds_out_subjects() {
        let clips = corpus();
        let ranges = SentenceSplit::consecutive(20, 5, 5);
        let s = Split::sentence(&clips, &ranges, &["M005".into()]);
        // Two subjects × (neutral 1–20 + angry 1–20) train; ids 31–40 (neutral only) nowhere.
        assert_eq!(s.train.len(), 2 * 2 * 20);
        assert_eq!(s.val.len(), 2 * 2 * 5);
        assert_eq!(s.test.len(), 2 * 2 * 5);
        assert_eq!(s.unseen.len(), 2 * 5);
        let ids = |v: &[usize]| {
            v.iter()
                .map(|&i| clips[i].sentence)
                .collect::<BTreeSet<_>>()
        };
        assert!(ids(&s.train).is_disjoint(&ids(&s.test)));
        assert!(ids(&s.train).is_disjoint(&ids(&s.val)));
        assert!(s.unseen.iter().all(|&i| clips[i].subject == "M005"));
        assert!(
            s.train
                .iter()
                .chain(&s.val)
                .chain(&s.test)
                .all(|&i| clips[i].subject != "M005")
        );
        // Without ranges in the index the split says what to do instead.
        let index = Index {
            format: crate::store::FORMAT.into(),
            synthetic: true,
            description: String::new(),
            sentence_split: None,
            held_out_subjects: vec![],
            clips: clips.clone(),
        };
        let e = Split::new(SplitKind::Sentence, &clips, &index, 0).unwrap_err();
        assert!(e.contains("--split reference"), "{e}");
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
