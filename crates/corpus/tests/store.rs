//! Opening a prepared corpus: what its index may name.

use std::path::Path;

/// The shipped corpus's index with clip 0 renamed to `name`, opened from a temporary folder.
fn open_with_clip_named(name: &str) -> Result<corpus::Corpus, corpus::CorpusError> {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/synthetic_talking_corpus");
    let mut index: serde_json::Value =
        serde_json::from_slice(&std::fs::read(data.join("index.json")).unwrap()).unwrap();
    index["clips"][0]["name"] = serde_json::json!(name);
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("index.json"), index.to_string()).unwrap();
    corpus::Corpus::open(dir.path())
}

/// A clip name that would reach outside the corpus (`../../outside/secret` made `corpus
/// stats` and `train` read files there) is refused when the index is opened, naming it.
#[test]
fn clip_names_that_leave_the_corpus_are_refused_on_opening() {
    for bad in [
        "../../outside/secret",
        "a/b",
        "..",
        ".hidden",
        "a\\b",
        "x\u{0}y",
        "",
    ] {
        let e = open_with_clip_named(bad).unwrap_err().to_string();
        assert!(e.contains("index.json"), "{bad:?}: {e}");
        assert!(e.contains(&format!("{bad:?}")), "{bad:?}: {e}");
    }
    for good in ["M003_angry_level_1_001", "MS01 calm.v2"] {
        assert!(open_with_clip_named(good).is_ok(), "{good:?}");
    }
}
