//! The synthetic talking corpus: the shipped copy in `data/` is what the generator makes.

use std::path::{Path, PathBuf};

use corpus::synth::{self, SynthConfig};
use corpus::{Corpus, Emotion, Gender, SAMPLES_PER_FRAME};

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
    let clips = c.clips();
    let men = clips.iter().filter(|m| m.gender == Gender::Male).count();
    assert_eq!(men * 2, clips.len(), "balanced by gender");
    for e in Emotion::ALL {
        for l in e.levels() {
            let n = clips
                .iter()
                .filter(|m| m.emotion == e && m.intensity == l)
                .count();
            assert_eq!(n, 6 * 2, "{e} level {l}");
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
fn regenerating_with_default_flags_reproduces_the_shipped_copy() {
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
    let fresh = Corpus::open(out.path()).unwrap();
    for m in shipped.clips() {
        let (face_a, shape_a) = shipped.load_face(m).unwrap();
        let (face_b, shape_b) = fresh.load_face(m).unwrap();
        assert_eq!(face_a, face_b, "{}: face parameters differ", m.name);
        assert_eq!(shape_a, shape_b);
    }
    for m in shipped.clips().iter().step_by(11) {
        let a = shipped.load(m).unwrap();
        let b = fresh.load(m).unwrap();
        assert_eq!(a.audio.len(), b.audio.len(), "{}", m.name);
    }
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
