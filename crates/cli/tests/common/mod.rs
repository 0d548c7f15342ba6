//! What the CLI's integration tests share: running the binary, command lines with paths.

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
