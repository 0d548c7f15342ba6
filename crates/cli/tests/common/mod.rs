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
