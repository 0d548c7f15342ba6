//! HuBERT (Base layout) and wav2vec 2.0 (Large "stable layer norm" layout) against the
//! independent NumPy implementation in `tools/wav2vec2_reference.py`, on tiny random
//! checkpoints in Hugging Face layout.

use std::path::Path;

use burn::tensor::Device;
use speech::SpeechEncoder;

fn check(name: &str) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("reference.json")).unwrap())
            .unwrap();
    let floats = |x: &serde_json::Value| -> Vec<f32> {
        x.as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect()
    };
    let audio = floats(&v["audio"]);
    let enc = speech::wav2vec2::load(&dir, &Device::flex()).unwrap();
    let f = enc.encode(&audio).unwrap();
    assert_eq!(f.frames, v["frames"].as_u64().unwrap() as usize, "{name}");
    assert_eq!(f.dim, v["dim"].as_u64().unwrap() as usize);
    assert_eq!(enc.frames(audio.len()), f.frames);
    let want = floats(&v["last_hidden_state"]);
    let err = f
        .data
        .iter()
        .zip(&want)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(err < 1e-4, "{name}: last hidden state max error {err}");
    let layers = enc.all_layers(&audio).unwrap();
    let want_layers = v["hidden_states"].as_array().unwrap();
    assert_eq!(layers.len(), want_layers.len());
    for (i, (l, w)) in layers.iter().zip(want_layers).enumerate() {
        let w = floats(w);
        let err = l
            .data
            .iter()
            .zip(&w)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(err < 1e-4, "{name}: layer {i} max error {err}");
    }
}

#[test]
fn hubert_base_layout_matches_numpy() {
    check("hubert_tiny");
}

#[test]
fn wav2vec2_large_layout_matches_numpy() {
    check("wav2vec2_large_tiny");
}

#[test]
fn bad_folders_are_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    let e = speech::wav2vec2::load(dir.path(), &Device::flex())
        .unwrap_err()
        .to_string();
    assert!(e.contains("config.json"), "{e}");
    std::fs::write(dir.path().join("config.json"), "{\"hidden_size\": 4}").unwrap();
    let e = speech::wav2vec2::load(dir.path(), &Device::flex())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("config.json") && e.contains("not a HuBERT"),
        "{e}"
    );
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/hubert_tiny/config.json");
    std::fs::copy(src, dir.path().join("config.json")).unwrap();
    let e = speech::wav2vec2::load(dir.path(), &Device::flex())
        .unwrap_err()
        .to_string();
    assert!(e.contains("no model.safetensors"), "{e}");
    let enc = speech::wav2vec2::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/hubert_tiny"),
        &Device::flex(),
    )
    .unwrap();
    assert!(
        enc.encode(&[0.0; 5]).is_err(),
        "shorter than the receptive field"
    );
}
