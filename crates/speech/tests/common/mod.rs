//! What the speech tests share: the fixtures folder, the NumPy references' JSON, and the
//! largest difference from a reference.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

pub fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

/// `reference.json` of a fixture folder (written by the `tools/*_reference.py` scripts).
pub fn reference(dir: &Path) -> serde_json::Value {
    let path = dir.join("reference.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    serde_json::from_str(&text).unwrap()
}

pub fn floats(x: &serde_json::Value) -> Vec<f32> {
    x.as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap() as f32)
        .collect()
}

#[allow(unused_imports)] // not every test file compares with a reference
pub use testkit::max_abs_diff;

/// A 32-bit float WAV of interleaved `samples` (`channels` of them a frame) at `rate`.
pub fn float_wav(path: &Path, channels: u16, rate: u32, samples: &[f32]) {
    let spec = hound::WavSpec {
        channels,
        sample_rate: rate,
        bits_per_sample: 32,
        sample_format: hound::SampleFormat::Float,
    };
    let mut w = hound::WavWriter::create(path, spec).unwrap();
    for &s in samples {
        w.write_sample(s).unwrap();
    }
    w.finalize().unwrap();
}
