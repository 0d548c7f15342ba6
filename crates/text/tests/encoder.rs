//! The encoder interface, the learned fallback and the embedding cache (on the tiny CLIP).

use std::path::Path;

use burn::tensor::Device;
use text::{EmbeddingCache, LearnedText, LearnedVocab, TextEncoder};

fn tiny_clip() -> text::Clip {
    text::load_clip(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/clip_tiny"),
        &Device::flex(),
    )
    .unwrap()
}

#[test]
fn cache_encodes_each_sentence_once_and_persists() {
    let device = Device::flex();
    let clip = tiny_clip();
    let mut cache = EmbeddingCache::new(&clip);
    let s = [
        "A woman feels furious.",
        "An impassive man.",
        "A woman feels furious.",
    ];
    let a = cache.get(&clip, &s, &device).unwrap();
    assert_eq!(
        (cache.hits, cache.misses),
        (1, 2),
        "duplicates encoded once"
    );
    assert_eq!(a[0], a[2]);
    let direct = clip
        .encode(&["An impassive man."], &device)
        .unwrap()
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap();
    assert!(a[1].iter().zip(&direct).all(|(x, y)| (x - y).abs() < 1e-6));
    let _ = cache.get(&clip, &s[..2], &device).unwrap();
    assert_eq!(cache.misses, 2, "second epoch is all hits");

    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("text_cache.json");
    cache.save(&p).unwrap();
    let again = EmbeddingCache::open(&p, &clip).unwrap();
    assert_eq!(again.entries, cache.entries);
    // A cache from another encoder is refused.
    std::fs::write(
        &p,
        serde_json::json!({"encoder": "other", "dim": 16, "entries": {}}).to_string(),
    )
    .unwrap();
    let e = EmbeddingCache::open(&p, &clip).unwrap_err().to_string();
    assert!(e.contains("text_cache.json") && e.contains("other"), "{e}");
}

#[test]
fn learned_encoder_averages_word_embeddings() {
    let device = Device::flex();
    let vocab = LearnedVocab::build(["A man feels annoyed.", "A woman shows rage."]);
    assert_eq!(vocab.words[0], "<unk>");
    assert!(vocab.words.contains(&"annoyed".to_string()) && vocab.words.len() == 8);
    let m = LearnedText::new(&vocab, 6, &device);
    let e = m.forward(&vocab, &["a man", "man a", "a zebra"], &device);
    assert_eq!(e.dims(), [3, 6]);
    let v = e
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap();
    assert!(
        v[..6]
            .iter()
            .zip(&v[6..12])
            .all(|(a, b)| (a - b).abs() < 1e-6),
        "order does not matter"
    );
    let w = m
        .embedding
        .weight
        .val()
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap();
    let a = vocab.words.iter().position(|x| x == "a").unwrap();
    // "a zebra": mean of "a" and <unk>.
    for k in 0..6 {
        assert!((v[12 + k] - (w[a * 6 + k] + w[k]) / 2.0).abs() < 1e-6);
    }
}

#[test]
fn clip_encoder_rejects_over_long_text() {
    let clip = tiny_clip();
    let long = "furious ".repeat(90);
    let e = clip
        .encode(&[long.as_str()], &Device::flex())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("context length"), "{e}");
}
