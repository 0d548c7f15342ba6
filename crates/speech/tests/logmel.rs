//! Whisper's log-mel against the independent NumPy reference (`tools/speech_reference.py`).

#[test]
fn logmel_matches_numpy_reference() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/logmel_reference.json");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let audio: Vec<f32> = v["audio"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect();
    let want: Vec<f32> = v["logmel"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect();
    let (got, frames) = speech::logmel::log_mel(&audio);
    assert_eq!(frames, v["frames"].as_u64().unwrap() as usize);
    assert_eq!(got.len(), want.len());
    let max_err = got
        .iter()
        .zip(&want)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(max_err < 1e-4, "max abs error {max_err}");
}
