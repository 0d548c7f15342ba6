//! The synthetic talking corpus: the shipped copy in `data/` is what the generator makes.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use corpus::synth::{self, SynthConfig};
use corpus::{Corpus, Emotion, Gender, SAMPLES_PER_FRAME, Split, SplitKind};

/// eSpeak keeps global state (its voice is re-set by name, and a second initialisation
/// resets it underneath), so the tests that speak run one at a time.
static ESPEAK: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn shipped() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(synth::DEFAULT_DIR)
}

#[test]
fn shipped_corpus_is_balanced_and_labelled_synthetic() {
    let c = Corpus::open(shipped()).unwrap();
    assert!(c.index.synthetic);
    assert!(c.index.description.starts_with("SYNTHETIC"));
    assert_eq!(c.index.held_out_subjects, vec!["MS04".to_string()]);
    let clips = c.clips();
    let trained: Vec<_> = clips.iter().filter(|m| m.subject != "MS04").collect();
    let men = trained.iter().filter(|m| m.gender == Gender::Male).count();
    assert_eq!(
        men * 2,
        trained.len(),
        "training subjects balanced by gender"
    );
    for e in Emotion::ALL {
        for l in e.levels() {
            let n = clips
                .iter()
                .filter(|m| m.emotion == e && m.intensity == l)
                .count();
            assert_eq!(n, 6 * 2 + 1, "{e} level {l}");
        }
    }
    for m in clips.iter().step_by(37) {
        let clip = c.load(m).unwrap();
        assert_eq!(clip.audio.len(), m.frames * SAMPLES_PER_FRAME);
        // Speech is audible and the jaw moves while it is.
        let peak = clip.audio.iter().fold(0.0f32, |a, &v| a.max(v.abs()));
        assert!(peak > 0.05, "{}: peak {peak}", m.name);
        let jaw: Vec<f32> = (0..m.frames).map(|t| clip.face[t * 103 + 100]).collect();
        let range = jaw.iter().cloned().fold(f32::MIN, f32::max)
            - jaw.iter().cloned().fold(f32::MAX, f32::min);
        assert!(range > 0.05, "{}: jaw range {range}", m.name);
    }
}

#[test]
fn the_shipped_split_is_sentence_disjoint_with_an_unseen_voice() {
    let c = Corpus::open(shipped()).unwrap();
    let clips = c.clips();
    let s = Split::new(SplitKind::Sentence, clips, &c.index, 0).unwrap();
    let texts = |part: &[usize]| -> BTreeSet<String> {
        part.iter()
            .map(|&i| clips[i].transcript.clone().unwrap())
            .collect()
    };
    let (train, val, test) = (texts(&s.train), texts(&s.val), texts(&s.test));
    assert!(train.is_disjoint(&test), "a test sentence is trained on");
    assert!(
        train.is_disjoint(&val),
        "a validation sentence is trained on"
    );
    assert!(texts(&s.unseen).is_subset(&test));
    assert!(
        train.len() >= 40 && test.len() >= 8,
        "{} / {}",
        train.len(),
        test.len()
    );
    // Every training subject is in every part; the held-out voice only in `unseen`.
    let subjects = |part: &[usize]| -> BTreeSet<String> {
        part.iter().map(|&i| clips[i].subject.clone()).collect()
    };
    let six: BTreeSet<String> = synth::subject_ids(6).into_iter().collect();
    for (name, part) in [("train", &s.train), ("val", &s.val), ("test", &s.test)] {
        assert_eq!(subjects(part), six, "{name}");
    }
    assert_eq!(subjects(&s.unseen), BTreeSet::from(["MS04".to_string()]));
    assert_eq!(
        s.unseen.len(),
        22,
        "one test sentence per emotion × intensity"
    );
    // About 80 / 10 / 10, and every emotion is tested.
    let n = (s.train.len() + s.val.len() + s.test.len()) as f64;
    assert!(
        (s.test.len() as f64 / n - 0.1).abs() < 0.02,
        "{}",
        s.test.len()
    );
    let tested: BTreeSet<Emotion> = s.test.iter().map(|&i| clips[i].emotion).collect();
    assert_eq!(tested.len(), Emotion::ALL.len());
}

#[test]
fn regenerating_with_default_flags_reproduces_the_shipped_copy() {
    // `corpus synth` runs in a process of its own, and eSpeak carries state from one session
    // to the next within a process (another corpus spoken first changes clip lengths): so
    // this check runs in a fresh process too, this test binary re-run for this test alone.
    const CHILD: &str = "VQFACE_SYNTH_REGEN_CHILD";
    if std::env::var_os(CHILD).is_none() {
        let name = "regenerating_with_default_flags_reproduces_the_shipped_copy";
        let o = std::process::Command::new(std::env::current_exe().unwrap())
            .args([name, "--exact", "--test-threads=1"])
            .env(CHILD, "1")
            .output()
            .unwrap();
        let log = format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(o.status.success(), "{log}");
        assert!(log.contains("1 passed"), "the child ran no test: {log}");
        return;
    }
    let _g = ESPEAK.lock().unwrap_or_else(|p| p.into_inner());
    let out = tempfile::tempdir().unwrap();
    let cfg = SynthConfig {
        quiet: true,
        ..SynthConfig::default()
    };
    let made = synth::generate(out.path(), &cfg).unwrap();
    let shipped = Corpus::open(shipped()).unwrap();
    assert_eq!(
        made.clips, shipped.index.clips,
        "same clips, frame counts, transcripts"
    );
    assert_eq!(made.sentence_split, shipped.index.sentence_split);
    assert_eq!(made.held_out_subjects, shipped.index.held_out_subjects);
    let fresh = Corpus::open(out.path()).unwrap();
    for m in shipped.clips() {
        let a = shipped.load(m).unwrap();
        let b = fresh.load(m).unwrap();
        assert_eq!(a.face, b.face, "{}: face parameters differ", m.name);
        assert_eq!(a.shape, b.shape, "{}: shape differs", m.name);
        // The audio samples themselves, not only their count.
        assert_eq!(a.audio, b.audio, "{}: audio differs", m.name);
    }
}

#[test]
fn a_sentence_file_is_spoken_by_the_corpus_subjects_and_split_by_line_order() {
    let _g = ESPEAK.lock().unwrap_or_else(|p| p.into_inner());
    let out = tempfile::tempdir().unwrap();
    let list: Vec<String> = [
        "Pack the box with five dozen jugs.",
        "A quick brown fox jumps over the lazy dog.",
        "We watched the boats sail out of the bay.",
        "Nobody knew where the old map had gone.",
        "Bring the lamp closer to the window.",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let cfg = SynthConfig {
        subjects: 2,
        held_out: 1,
        sentences: 1,
        sentence_list: Some(list.clone()),
        quiet: true,
        ..SynthConfig::default()
    };
    let index = synth::generate(out.path(), &cfg).unwrap();
    // 2 subjects × 22 conditions × 1 sentence, plus the held-out voice's 22.
    assert_eq!(index.clips.len(), 66);
    assert_eq!(index.held_out_subjects, vec!["MS02".to_string()]);
    let ranges = index.sentence_split.clone().unwrap();
    assert_eq!(
        (ranges.train, ranges.val, ranges.test),
        ([1, 3], [4, 4], [5, 5])
    );
    for m in &index.clips {
        let text = m.transcript.as_deref().unwrap();
        assert_eq!(text, list[m.sentence as usize - 1], "{}", m.name);
        if m.subject == "MS02" {
            assert_eq!(
                m.sentence, 5,
                "the held-out voice speaks test sentences only"
            );
        }
    }
    // Same ids and voices as the shipped corpus.
    let shipped = Corpus::open(shipped()).unwrap();
    let voice = |c: &[corpus::ClipMeta], s: &str| {
        c.iter()
            .find(|m| m.subject == s)
            .and_then(|m| m.source_audio.clone())
    };
    assert_eq!(voice(&index.clips, "WS01"), voice(shipped.clips(), "WS01"));
    // Too few sentences is refused.
    let bad = SynthConfig {
        sentence_list: Some(list[..2].to_vec()),
        ..cfg
    };
    let e = synth::generate(tempfile::tempdir().unwrap().path(), &bad).unwrap_err();
    assert!(e.to_string().contains("at least 3"), "{e}");
}

#[test]
fn a_clip_with_wrong_audio_length_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let src = Corpus::open(shipped()).unwrap();
    let meta = src.clips()[0].clone();
    let mut clip = src.load(&meta).unwrap();
    corpus::store::write_clip(dir.path(), &clip).unwrap();
    corpus::store::write_index(dir.path(), true, "test").unwrap();
    // Replace the audio with one frame less.
    clip.audio.truncate(clip.audio.len() - SAMPLES_PER_FRAME);
    corpus::store::write_flac(
        &corpus::store::audio_path(dir.path(), &meta.name),
        &clip.audio,
        16_000,
    )
    .unwrap();
    let c = Corpus::open(dir.path()).unwrap();
    let e = c.load(&meta).unwrap_err().to_string();
    assert!(e.contains(&meta.name) && e.contains("audio has"), "{e}");
    // A missing audio file names the file.
    std::fs::remove_file(corpus::store::audio_path(dir.path(), &meta.name)).unwrap();
    let e = c.load(&meta).unwrap_err().to_string();
    assert!(e.contains(".flac"), "{e}");
    // And a corpus directory without an index says so.
    let e = Corpus::open(dir.path().join("nope"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("index.json"), "{e}");
}
