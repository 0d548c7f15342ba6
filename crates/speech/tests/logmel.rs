//! Whisper's log-mel against the independent NumPy reference (`tools/speech_reference.py`).

mod common;

use common::{fixtures, floats, max_abs_diff};

#[test]
fn logmel_matches_numpy_reference() {
    let path = fixtures().join("logmel_reference.json");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let audio = floats(&v["audio"]);
    let want = floats(&v["logmel"]);
    let (got, frames) = speech::logmel::log_mel(&audio);
    assert_eq!(frames, v["frames"].as_u64().unwrap() as usize);
    assert_eq!(got.len(), want.len());
    let max_err = max_abs_diff(&got, &want);
    assert!(max_err < 1e-4, "max abs error {max_err}");
}
