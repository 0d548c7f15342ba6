//! The tiny run the server's tests and the studio's train (shared by path: the two are in
//! different crates).

use std::path::Path;

/// `train --preset tiny --max-clips 30 --epochs 1 --speech logmel --text hashed --name t
/// --quiet --runs RUNS`.
pub fn tiny_run(runs: &Path) -> vqface::train::TrainRequest {
    use vqface::encoders::{SpeechKind, TextKind};
    vqface::train::TrainRequest {
        preset: vqvae2::Preset::Tiny,
        max_clips: Some(30),
        epochs: Some(1),
        speech: SpeechKind::Logmel,
        text: TextKind::Hashed,
        name: Some("t".into()),
        quiet: true,
        runs: runs.to_path_buf(),
        ..Default::default()
    }
}
