//! 3DMEAD + MEAD preparation on a fixture in exactly EMOTE's layout
//! (`tools/make_corpus_fixtures.py` writes it).

use std::path::{Path, PathBuf};

use corpus::{Corpus, Emotion, FRAME_DIM, SAMPLES_PER_FRAME};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/emote")
}

#[test]
fn prepares_good_clips_and_reports_each_bad_one() {
    let out = tempfile::tempdir().unwrap();
    let f = fixture();
    let report = corpus::emote::prepare(&f, &f.join("mead"), out.path(), true).unwrap();
    assert_eq!(report.prepared, 2, "{:?}", report.skipped);
    let reasons: Vec<String> = report
        .skipped
        .iter()
        .map(|(p, r)| format!("{}: {r}", p.display()))
        .collect();
    let has = |needle: &str, path_part: &str| {
        assert!(
            reasons
                .iter()
                .any(|r| r.contains(needle) && r.contains(path_part)),
            "no {needle:?} for {path_part}: {reasons:#?}"
        )
    };
    has("missing MEAD audio", "happy/level_1/003");
    has("length mismatch", "sad/level_3/004");
    has("not a readable HDF5", "angry/level_1/005");
    has("unknown emotion folder", "joyful");
    assert_eq!(report.skipped.len(), 4);

    let expected: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(f.join("expected.json")).unwrap()).unwrap();
    let c = Corpus::open(out.path()).unwrap();
    assert!(!c.index.synthetic);
    assert_eq!(c.clips().len(), 2);
    for meta in c.clips() {
        let want = &expected[&meta.name];
        let clip = c.load(meta).unwrap();
        let frames = want["frames"].as_u64().unwrap() as usize;
        assert_eq!(meta.frames, frames);
        assert_eq!(
            clip.audio.len(),
            frames * SAMPLES_PER_FRAME,
            "audio is exactly T × 40 ms"
        );
        let sum: f64 = clip.face.iter().map(|&v| v as f64).sum();
        assert!(
            (sum - want["face_sum"].as_f64().unwrap()).abs() < 1e-3,
            "{sum}"
        );
        for (i, v) in want["face_first"].as_array().unwrap().iter().enumerate() {
            assert_eq!(clip.face[i], v.as_f64().unwrap() as f32);
        }
        let last = &clip.face[(frames - 1) * FRAME_DIM + 100..frames * FRAME_DIM];
        for (a, v) in last.iter().zip(want["jaw_last"].as_array().unwrap()) {
            assert_eq!(*a, v.as_f64().unwrap() as f32);
        }
        assert_eq!(
            clip.shape[0],
            want["shape_first"][0].as_f64().unwrap() as f32
        );
        // The fixture's audio is a 180 Hz tone at 0.3 amplitude (modulated): it survives.
        let peak = clip.audio.iter().fold(0.0f32, |m, &v| m.max(v.abs()));
        assert!(peak > 0.2 && peak < 0.4, "peak {peak}");
    }
    let angry = c.find("M003_front_angry_level2_001").unwrap();
    assert_eq!(
        (angry.emotion, angry.intensity, angry.sentence),
        (Emotion::Angry, 2, 1)
    );

    // Re-running prepares nothing new and keeps the clips.
    let again = corpus::emote::prepare(&f, &f.join("mead"), out.path(), true).unwrap();
    assert_eq!((again.prepared, again.already), (0, 2));
}

#[test]
fn corrupt_and_wrong_shape_hdf5_are_clear_errors() {
    let f = fixture().join(
        "reconstructions/EMICA-MEAD_flame2020/W009/front/angry/level_1/005/shape_pose_cam.hdf5",
    );
    let e = corpus::emote::read_hdf5(&f).unwrap_err().to_string();
    assert!(
        e.contains("shape_pose_cam.hdf5") && e.contains("HDF5"),
        "{e}"
    );
    let missing = corpus::emote::read_hdf5(Path::new("/nonexistent/x.hdf5"))
        .unwrap_err()
        .to_string();
    assert!(missing.contains("/nonexistent/x.hdf5"), "{missing}");
}

#[test]
fn an_empty_root_is_an_error_naming_it_not_zero_clips_prepared() {
    let empty = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    let e = corpus::emote::prepare(empty.path(), empty.path(), &out.path().join("c"), true)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no clips found") && e.contains(&empty.path().display().to_string()),
        "{e}"
    );
    assert!(
        !out.path().join("c").exists(),
        "nothing is created for an empty root"
    );
}
