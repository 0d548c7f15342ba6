//! What the CLI's integration tests share: running the binary, command lines with paths.
#![allow(dead_code)] // each test binary uses a part

use std::path::Path;
use std::process::{Command, Output};

/// Runs the `cli` binary with `args`, speech features cached in a test-only directory.
pub fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cli"))
        .args(args)
        .env(
            "VQFACE_CACHE_DIR",
            std::env::temp_dir().join("vqface-test-features"),
        )
        .output()
        .expect("run cli")
}

/// The arguments of a command line: whitespace separates them, and each `{}` stands for the
/// next of `paths`.
pub fn line_args<'a>(line: &'a str, paths: &[&'a Path]) -> Vec<&'a str> {
    let mut paths = paths.iter();
    let mut path = || {
        paths
            .next()
            .and_then(|p| p.to_str())
            .expect("a UTF-8 path per {}")
    };
    line.split_whitespace()
        .map(|a| if a == "{}" { path() } else { a })
        .collect()
}

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A command that must fail with a clear message (exit status 1 from anyhow, never a panic's
/// 101 or an abort's signal) whose text contains every one of `want`.
pub fn refused(args: &[&str], want: &[&str]) {
    let o = run(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    for w in want {
        assert!(err.contains(w), "{args:?}: {w:?} not in {err}");
    }
}

/// A command line that names a choice that does not exist (`--model talkshow`): refused by
/// the argument parser as a usage error (exit status 2) whose text contains every one of
/// `want`, before anything runs.
pub fn refused_usage(args: &[&str], want: &[&str]) {
    let o = run(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    for w in want {
        assert!(err.contains(w), "{args:?}: {w:?} not in {err}");
    }
}

/// What a finished run holds that a resume must reproduce exactly: each checkpoint's weights
/// digest (not the file's bytes, which hold per-process parameter ids), each stage's
/// state.json and loss log.
pub fn run_digest(run: &Path) -> Vec<(String, String)> {
    let mut out = Vec::new();
    for stage in ["stage1", "stage2"] {
        for name in ["last.bpk", "best.bpk"] {
            let p = run.join(stage).join(name);
            if p.exists() {
                let d = vqvae2::loader::weights_digest(&p).unwrap();
                out.push((format!("{stage}/{name}"), format!("{d:016x}")));
            }
        }
        for name in ["state.json", "log.csv"] {
            let p = run.join(stage).join(name);
            let text = std::fs::read_to_string(&p).unwrap_or_default();
            out.push((format!("{stage}/{name}"), text));
        }
    }
    out
}

/// The first entry of [`run_digest`] in which `b` differs from `a`.
pub fn first_difference(a: &[(String, String)], b: &[(String, String)]) -> Option<String> {
    if a.len() != b.len() {
        return Some(format!("{} entries against {}", a.len(), b.len()));
    }
    a.iter()
        .zip(b)
        .find(|(x, y)| x != y)
        .map(|(x, _)| x.0.clone())
}

/// `cli train` of a tiny run (`--preset tiny`, 24 clips, log-mel speech, hashed text) named
/// `name` under `runs`, for `epochs` epochs of each stage, its features cached in `cache`.
pub fn tiny_training(cache: &Path, runs: &Path, name: &str, epochs: usize) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_cli"));
    c.args([
        "train",
        "--preset",
        "tiny",
        "--max-clips",
        "24",
        "--speech",
        "logmel",
    ])
    .args(["--text", "hashed", "--quiet", "--name", name, "--epochs"])
    .arg(epochs.to_string())
    .arg("--runs")
    .arg(runs)
    .env("VQFACE_CACHE_DIR", cache);
    c
}

/// 16-bit PCM WAV of interleaved `samples`.
pub fn write_wav(path: &Path, sample_rate: u32, channels: u16, samples: &[i16]) {
    let spec = hound::WavSpec {
        channels,
        sample_rate,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut w = hound::WavWriter::create(path, spec).unwrap();
    for &v in samples {
        w.write_sample(v).unwrap();
    }
    w.finalize().unwrap();
}
