//! `cli`: the vqface command line. Wires the research crates together.

mod args;
mod corpus_cmd;
mod device_cmd;
mod eval_cmd;
mod flame_cmd;
mod generate_cmd;
mod metrics_cmd;
mod render_cmd;
mod retarget_cmd;
mod serve_cmd;
mod speech_cmd;
mod text_cmd;
mod train_cmd;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "cli",
    version,
    about = "vqface: emotion-controllable 3D talking faces (FLAME, hierarchical VQ-VAE)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Decode a face-parameter sequence (T, 103) into FLAME vertices (T, V, 3).
    Flame(flame_cmd::FlameArgs),
    /// Write the synthetic FLAME-layout head, its regions and a demo sequence to a folder.
    SyntheticHead(flame_cmd::SyntheticArgs),
    /// MVE, LVE, FDD, MEE, CE and Diversity of predicted vertices against ground truth.
    Metrics(metrics_cmd::MetricsArgs),
    /// Render vertex sequences to MP4 (with audio), PNG frames, heatmaps or a .glb.
    Render(render_cmd::RenderArgs),
    /// Train stage 1 then stage 2 (default: the synthetic corpus, quick preset), or a Table 1
    /// baseline beside a run (`--model faceformer`).
    Train(Box<train_cmd::TrainArgs>),
    /// Evaluate a run: Table 1 and/or Table 2 beside the published numbers, Figure-3 heatmaps.
    Eval(eval_cmd::EvalArgs),
    /// Speech + an emotion sentence → animated face (.npy, .glb, OBJ, MP4).
    Generate(generate_cmd::GenerateArgs),
    /// Vertices → blendshape weights of a rig (OBJ targets or a .glb): JSON, Live Link CSV, .glb.
    Retarget(retarget_cmd::RetargetArgs),
    /// Serve the run over HTTP and WebSocket (generate, stream) with the browser studio at /.
    Serve(serve_cmd::ServeArgs),
    /// Speech features (log-mel, Whisper, HuBERT, wav2vec 2.0) of an audio file as .npy.
    Speech(speech_cmd::SpeechArgs),
    /// Prepare, synthesise and inspect talking-face corpora.
    Corpus(corpus_cmd::CorpusArgs),
    /// Encode sentences with CLIP's text tower, MiniLM or the learned fallback: (N, D) float32.
    Text(text_cmd::TextArgs),
    /// Stage 1's forward, a training step and 10 s of generation on a device (wgpu) against
    /// the CPU: outputs compared within a tolerance, timings side by side.
    DeviceCheck(device_cmd::DeviceCheckArgs),
}

/// Runs the command; an error is printed on one line, each cause once.
fn main() -> std::process::ExitCode {
    match run(Cli::parse().command) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("Error: {}", vqface::error::report(e.as_ref()));
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Flame(a) => flame_cmd::run(a),
        Command::SyntheticHead(a) => flame_cmd::synthetic(a),
        Command::Metrics(a) => metrics_cmd::run(a),
        Command::Render(a) => render_cmd::run(a),
        Command::Text(a) => text_cmd::run(a),
        Command::Corpus(a) => corpus_cmd::run(a),
        Command::Eval(a) => eval_cmd::run(a),
        Command::Generate(a) => generate_cmd::run(a),
        Command::Speech(a) => speech_cmd::run(a),
        Command::Serve(a) => serve_cmd::run(a),
        Command::Retarget(a) => retarget_cmd::run(a),
        Command::Train(a) => train_cmd::run(*a),
        Command::DeviceCheck(a) => device_cmd::run(a),
    }
}
