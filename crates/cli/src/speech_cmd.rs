//! `cli speech`: speech features of an audio file as `.npy`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Result, bail};
use flame::npy::NpyArray;
use vqface::encoders::SpeechKind;

#[derive(clap::Args)]
pub struct SpeechArgs {
    /// logmel, whisper (its own 30 s window), whisper-trim (audio + 1 s of padding), hubert or
    /// wav2vec2.
    #[arg(long)]
    encoder: SpeechKind,
    /// Model folder (Hugging Face, or CTranslate2 for Whisper; default Whisper tiny.en from setup).
    #[arg(long)]
    weights: Option<PathBuf>,
    #[arg(long)]
    audio: PathBuf,
    #[arg(long)]
    out: PathBuf,
    /// Interpolate to this many frames per second (25 = face frames); default: the encoder's own.
    #[arg(long)]
    fps: Option<u32>,
    /// HuBERT / wav2vec 2.0: every hidden state, `(L + 1, T, D)`.
    #[arg(long)]
    all_layers: bool,
}

/// Highest frame rate `speech --fps` interpolates to.
pub const MAX_FPS: u32 = 1000;

pub fn run(a: SpeechArgs) -> Result<()> {
    if let Some(fps) = a.fps
        && !(1..=MAX_FPS).contains(&fps)
    {
        bail!("--fps {fps}: 1 to {MAX_FPS} frames per second");
    }
    vqface::encoders::check_speech_weights("--weights", a.encoder, a.weights.as_deref())?;
    if a.encoder.is_wav2vec2_family() && a.weights.is_none() {
        bail!(
            "--encoder {} needs --weights DIR (a Hugging Face model folder)",
            a.encoder
        );
    }
    let device = burn::tensor::Device::flex();
    let audio = speech::load_16k(&a.audio)?;
    let started = Instant::now();
    if a.all_layers {
        if !a.encoder.is_wav2vec2_family() {
            bail!("--all-layers is for hubert and wav2vec2");
        }
        let Some(dir) = &a.weights else {
            bail!("--encoder {} needs --weights DIR", a.encoder)
        };
        let m = speech::wav2vec2::load(dir, &device)?;
        let mut layers = m.all_layers(&audio.samples)?;
        if let Some(fps) = a.fps {
            let t = speech::align::face_frames(audio.samples.len(), speech::SPEECH_RATE, fps);
            layers = layers.iter().map(|f| f.to_frames(t)).collect();
        }
        let (n, t, d) = (layers.len(), layers[0].frames, layers[0].dim);
        let data: Vec<f32> = layers.into_iter().flat_map(|f| f.data).collect();
        vqface::assets::ensure_parent(&a.out)?;
        NpyArray::from_f32(vec![n, t, d], data).write(&a.out)?;
        println!("wrote {} ({n} × {t} × {d})", a.out.display());
        return Ok(());
    }
    let (name, enc) = vqface::encoders::speech_encoder(a.encoder, a.weights.as_deref(), &device)?;
    let mut f = enc.encode(&audio.samples)?;
    if let Some(fps) = a.fps {
        f = f.to_frames(speech::align::face_frames(
            audio.samples.len(),
            speech::SPEECH_RATE,
            fps,
        ));
    }
    let secs = started.elapsed().as_secs_f64();
    vqface::assets::ensure_parent(&a.out)?;
    NpyArray::from_f32(vec![f.frames, f.dim], f.data).write(&a.out)?;
    println!(
        "{name}: {} frames × {} at {:.1} fps; {:.2} s for {:.2} s of audio (real-time factor {:.3}); wrote {}",
        f.frames,
        f.dim,
        f.fps,
        secs,
        audio.duration_s(),
        secs / audio.duration_s(),
        a.out.display()
    );
    Ok(())
}
