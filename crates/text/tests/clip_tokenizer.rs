//! CLIP's tokenizer against OpenAI's algorithm run in Python (`tools/text_reference.py`).

use std::path::Path;

use text::ClipTokenizer;
use text::clip_tokenizer::CONTEXT_LENGTH;

fn fixtures() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures"))
}

fn host(t: burn::tensor::Tensor<2>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap()
}

/// A JSON array of token ids.
fn ids(v: &serde_json::Value) -> Vec<u32> {
    let ids = v.as_array().expect("an array of token ids");
    ids.iter().map(|x| x.as_u64().unwrap() as u32).collect()
}

#[test]
fn token_ids_match_openai_clip() {
    let tok =
        ClipTokenizer::from_openai_bpe(&fixtures().join("bpe_simple_vocab_16e6.txt.gz")).unwrap();
    assert_eq!(tok.vocab_size(), 49408);
    let j: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(fixtures().join("clip_tokens.json")).unwrap(),
    )
    .unwrap();
    assert_eq!((tok.sot, tok.eot), (49406, 49407));
    for case in j["cases"].as_array().unwrap() {
        let text = case["text"].as_str().unwrap();
        let want = ids(&case["ids"]);
        assert_eq!(tok.encode(text), want, "{text:?}");
        let framed = tok.tokenize(text).unwrap();
        assert_eq!(framed.len(), CONTEXT_LENGTH);
        assert_eq!(framed[0], tok.sot);
        assert_eq!(framed[want.len() + 1], tok.eot);
    }
}

#[test]
fn long_text_is_an_error_or_truncated() {
    let tok =
        ClipTokenizer::from_openai_bpe(&fixtures().join("bpe_simple_vocab_16e6.txt.gz")).unwrap();
    let long = "word ".repeat(100);
    let e = tok.tokenize(&long).unwrap_err().to_string();
    assert!(e.contains("102 tokens") && e.contains("77"), "{e}");
    let t = tok.tokenize_truncate(&long);
    assert_eq!(t.len(), 77);
    assert_eq!(t[76], tok.eot);
}

#[test]
fn bad_vocabulary_files_are_reported() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let p = dir.join("bpe.txt");
    std::fs::write(&p, "#version\na b\n").unwrap();
    let e = ClipTokenizer::from_openai_bpe(&p).unwrap_err().to_string();
    assert!(e.contains("bpe.txt") && e.contains("merge lines"), "{e}");
    let e = ClipTokenizer::from_openai_bpe(&dir.join("missing.gz"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing.gz"), "{e}");
}

#[test]
fn hugging_face_vocab_and_merges_load() {
    let dir = fixtures().join("clip_hf_small");
    let tok =
        ClipTokenizer::from_hf_files(&dir.join("vocab.json"), &dir.join("merges.txt")).unwrap();
    assert_eq!(tok.vocab_size(), 512 + 3000 + 2);
    let cases: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("tokens.json")).unwrap()).unwrap();
    for case in cases.as_array().unwrap() {
        let text = case["text"].as_str().unwrap();
        let want = ids(&case["ids"]);
        assert_eq!(tok.encode(text), want, "{text:?}");
    }
}

#[test]
fn tiny_clip_text_tower_matches_numpy() {
    use burn::tensor::{Device, Int, Tensor, TensorData};
    let dir = fixtures().join("clip_tiny");
    let clip = text::load_clip(&dir, &Device::flex()).unwrap();
    assert_eq!(clip.config.projection_dim, 16);
    assert_eq!(clip.tokenizer.vocab_size(), 3514);
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("expected.json")).unwrap()).unwrap();
    let rows = j["ids"].as_array().unwrap();
    let ids: Vec<i64> = rows
        .iter()
        .flat_map(|r| r.as_array().unwrap().iter().map(|x| x.as_i64().unwrap()))
        .collect();
    let b = rows.len();
    let t = Tensor::<2, Int>::from_data(TensorData::new(ids, [b, 77]), &Device::flex());
    let got = host(clip.model.forward(t));
    let want: Vec<f32> = j["embeddings"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap() as f32)
        })
        .collect();
    let worst = testkit::max_abs_diff(&got, &want);
    assert!(
        worst < 1e-4,
        "CLIP text embeddings differ from NumPy by {worst}"
    );
}

#[test]
fn clip_folder_errors_name_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let e = text::load_clip(dir, &burn::tensor::Device::flex())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("config.json"), "{e}");
    std::fs::copy(
        fixtures().join("clip_tiny/config.json"),
        dir.join("config.json"),
    )
    .unwrap();
    let e = text::load_clip(dir, &burn::tensor::Device::flex())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("model.safetensors"), "{e}");
}

#[test]
fn openclip_layout_and_tokenizer_json_give_the_same_model() {
    use burn::tensor::{Device, Int, Tensor, TensorData};
    let device = Device::flex();
    let hf = text::load_clip(&fixtures().join("clip_tiny"), &device).unwrap();
    let oc = text::load_open_clip(&fixtures().join("clip_tiny_openclip"), &device).unwrap();
    assert_eq!(hf.config, oc.config);
    for s in ["A woman feels furious.", "Non-ASCII: café, 東京."] {
        assert_eq!(
            hf.tokenizer.encode(s),
            oc.tokenizer.encode(s),
            "tokenizer.json = vocab.json + merges.txt"
        );
    }
    let ids = hf.tokenizer.tokenize("An impassive man.").unwrap();
    let t = || {
        Tensor::<2, Int>::from_data(
            TensorData::new(ids.iter().map(|&x| x as i64).collect::<Vec<_>>(), [1, 77]),
            &device,
        )
    };
    let (a, b) = (host(hf.model.forward(t())), host(oc.model.forward(t())));
    assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-6));
}
