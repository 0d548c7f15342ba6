//! metrics::loudness against the independent NumPy implementation in
//! `tools/loudness_reference.py` (3 s of made-up 8 kHz speech with pauses and a noise floor).

use std::path::Path;

use flame::npy::NpzReader;
use metrics::loudness::{PauseRule, envelope, frame_db, lagged_correlation, pauses, quiet_level};

fn numbers(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn loudness_pauses_and_lag_match_numpy() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let mut npz = NpzReader::open(dir.join("loudness_case.npz")).unwrap();
    let audio = npz.read("audio").unwrap().to_f32().unwrap();
    let jaw = npz.read("jaw").unwrap().to_f64().unwrap();
    let text = std::fs::read_to_string(dir.join("loudness_expected.json")).unwrap();
    let e: serde_json::Value = serde_json::from_str(&text).unwrap();
    let int = |k: &str| e[k].as_u64().unwrap() as usize;
    let rule = PauseRule {
        below_speech_db: e["below_speech_db"].as_f64().unwrap(),
        min_frames: int("min_frames"),
        margin: int("margin"),
    };
    let db = frame_db(&audio, int("rate") as u32, int("fps") as u32, int("frames"));
    let want = numbers(&e["db"]);
    assert_eq!(db.len(), want.len());
    for (f, (g, w)) in db.iter().zip(&want).enumerate() {
        assert!((g - w).abs() < 1e-9, "frame {f}: {g} dB, NumPy {w}");
    }
    let level = quiet_level(&db, &rule);
    assert!((level - e["quiet_level"].as_f64().unwrap()).abs() < 1e-9);
    let p = pauses(&db, &rule);
    let got: Vec<f64> = (0..p.len()).filter(|&f| p[f]).map(|f| f as f64).collect();
    assert_eq!(got, numbers(&e["pauses"]));
    assert!(!got.is_empty(), "the case has a pause");
    let env = envelope(&db, &rule);
    for (g, w) in env.iter().zip(numbers(&e["envelope"])) {
        assert!((g - w).abs() < 1e-9);
    }
    let (lag, r) = lagged_correlation(&jaw, &env, int("max_lag")).unwrap();
    assert_eq!(lag, e["lag"].as_i64().unwrap());
    assert!((r - e["r"].as_f64().unwrap()).abs() < 1e-9, "{r}");
}
