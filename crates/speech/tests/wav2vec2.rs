//! HuBERT (Base layout) and wav2vec 2.0 (Large "stable layer norm" layout) against the
//! independent NumPy implementation in `tools/wav2vec2_reference.py`, on tiny random
//! checkpoints in Hugging Face layout.

mod common;

use burn::tensor::Device;
use common::{fixtures, floats, max_abs_diff, reference};
use speech::SpeechEncoder;

fn check(name: &str) {
    let dir = fixtures().join(name);
    let v = reference(&dir);
    let audio = floats(&v["audio"]);
    let enc = speech::wav2vec2::load(&dir, &Device::flex()).unwrap();
    let f = enc.encode(&audio).unwrap();
    assert_eq!(f.frames, v["frames"].as_u64().unwrap() as usize, "{name}");
    assert_eq!(f.dim, v["dim"].as_u64().unwrap() as usize);
    assert_eq!(enc.frames(audio.len()), f.frames);
    let want = floats(&v["last_hidden_state"]);
    let err = max_abs_diff(&f.data, &want);
    assert!(err < 1e-4, "{name}: last hidden state max error {err}");
    let layers = enc.all_layers(&audio).unwrap();
    let want_layers = v["hidden_states"].as_array().unwrap();
    assert_eq!(layers.len(), want_layers.len());
    for (i, (l, w)) in layers.iter().zip(want_layers).enumerate() {
        let w = floats(w);
        let err = max_abs_diff(&l.data, &w);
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
    let src = fixtures().join("hubert_tiny/config.json");
    std::fs::copy(src, dir.path().join("config.json")).unwrap();
    let e = speech::wav2vec2::load(dir.path(), &Device::flex())
        .unwrap_err()
        .to_string();
    assert!(e.contains("no model.safetensors"), "{e}");
    let enc = speech::wav2vec2::load(&fixtures().join("hubert_tiny"), &Device::flex()).unwrap();
    assert!(
        enc.encode(&[0.0; 5]).is_err(),
        "shorter than the receptive field"
    );
}
