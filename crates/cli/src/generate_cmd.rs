//! `cli generate`: speech + a sentence about emotion → animated face (parameters, vertices,
//! OBJ sequence, .glb), any audio length, windowed with cross-fade.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use burn::module::Module;
use flame::FlameLayer;
use flame::npy::NpyArray;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::pipeline::{self, RunConfig};

#[derive(clap::Args)]
pub struct GenerateArgs {
    /// Speech: WAV, FLAC, MP3, M4A/AAC, Ogg Vorbis; any rate and channel count.
    #[arg(long)]
    audio: PathBuf,
    /// The emotion sentence, e.g. "A woman feels furious.".
    #[arg(long)]
    text: String,
    /// A training subject id (its identity one-hot); unknown ids use the zero vector.
    #[arg(long)]
    subject: Option<String>,
    /// Sampled generations (each its own seed).
    #[arg(long, default_value_t = 1)]
    samples: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long)]
    out: PathBuf,
    /// The run (default: the newest under --runs).
    #[arg(long)]
    run: Option<PathBuf>,
    #[arg(long, default_value = "runs")]
    runs: PathBuf,
    /// FLAME model (default: the synthetic head in data/).
    #[arg(long)]
    flame: Option<PathBuf>,
    /// Shape (300,) .npy for the vertices (default zeros).
    #[arg(long)]
    shape: Option<PathBuf>,
    /// Also write one OBJ per frame (first sample) under OUT/obj/.
    #[arg(long)]
    obj: bool,
    /// Also render OUT/face.mp4 with the audio (needs ffmpeg).
    #[arg(long)]
    video: bool,
    /// Window and overlap in frames for long audio.
    #[arg(long, default_value_t = 256)]
    window: usize,
    #[arg(long, default_value_t = 32)]
    overlap: usize,
}

pub fn run(a: GenerateArgs) -> Result<()> {
    let started = Instant::now();
    if a.samples == 0 {
        bail!("--samples must be at least 1");
    }
    if a.text.trim().is_empty() {
        bail!("--text is empty: give a sentence such as \"A woman feels furious.\"");
    }
    let run = match &a.run {
        Some(r) => r.clone(),
        None => pipeline::newest_run(&a.runs)?,
    };
    let cfg = RunConfig::read(&run.join("run.json"))?;
    let device = vqvae2::device_from_name(&cfg.backend).map_err(anyhow::Error::msg)?;
    let stage1 = vqvae2::train::load_checkpoint(
        &pipeline::checkpoint(&run.join("stage1"))?,
        &cfg.stage1,
        &device,
    )?
    .valid();
    let stage2 = vqvae2::train2::load_stage2(
        &pipeline::checkpoint(&run.join("stage2"))?,
        &cfg.stage1,
        &cfg.stage2,
        &device,
    )?
    .valid();
    let audio = speech::load_16k(&a.audio)?;
    let frames = speech::align::face_frames(audio.samples.len(), speech::SPEECH_RATE, corpus::FPS);
    if frames == 0 {
        bail!("{}: shorter than one face frame (40 ms)", a.audio.display());
    }
    let (_, enc) = pipeline::speech_encoder(&cfg.speech, cfg.speech_weights.as_deref(), &device)?;
    let feats = enc.encode(&audio.samples)?.to_frames(frames);
    let (_, text_enc) = pipeline::text_encoder(&cfg.text, cfg.text_weights.as_deref(), &device)?;
    let text = text_enc
        .encode(&[a.text.as_str()], &device)?
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let identity = corpus::Identity {
        subjects: cfg.subjects.clone(),
    };
    let mut ids = a
        .subject
        .as_deref()
        .map(|s| identity.one_hot(s))
        .unwrap_or_else(|| vec![0.0; identity.len()]);
    if let Some(s) = &a.subject
        && identity.index(s).is_none()
    {
        eprintln!(
            "subject {s:?} was not in training ({}): using the zero identity",
            cfg.subjects.join(", ")
        );
    }
    ids.resize(cfg.stage1.n_ids, 0.0);
    let window = a.window.div_ceil(16) * 16;
    let mut params = Vec::with_capacity(a.samples * frames * corpus::FRAME_DIM);
    let gen_started = Instant::now();
    for k in 0..a.samples {
        let mut rng = ChaCha8Rng::seed_from_u64(a.seed.wrapping_add(k as u64));
        params.extend(vqvae2::stage2::generate_long(
            &stage2,
            &stage1,
            &feats.data,
            frames,
            &ids,
            &text,
            window,
            a.overlap,
            cfg.stage2.tau,
            &mut rng,
            &device,
        ));
    }
    let gen_s = gen_started.elapsed().as_secs_f64();
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let model = crate::flame_cmd::load_model(a.flame.as_deref())?;
    let shape = match &a.shape {
        Some(p) => NpyArray::read(p)?
            .to_f32()
            .with_context(|| format!("{}: not numeric", p.display()))?,
        None => vec![0.0; model.n_shape.min(300)],
    };
    let layer = FlameLayer::new(&model, &device);
    let per = frames * corpus::FRAME_DIM;
    let mut verts = Vec::new();
    for p in params.chunks_exact(per) {
        verts.extend(layer.decode_sequence_host(p, &shape)?);
    }
    let v = model.n_verts;
    let (pshape, vshape) = if a.samples == 1 {
        (vec![frames, corpus::FRAME_DIM], vec![frames, v, 3])
    } else {
        (
            vec![a.samples, frames, corpus::FRAME_DIM],
            vec![a.samples, frames, v, 3],
        )
    };
    let params_path = a.out.join("params.npy");
    NpyArray::from_f32(pshape, params).write(&params_path)?;
    let verts_path = a.out.join("verts.npy");
    let first = &verts[..frames * v * 3];
    NpyArray::from_f32(vshape, verts.clone()).write(&verts_path)?;
    let glb_path = a.out.join("face.glb");
    render::glb::write(
        &glb_path,
        first,
        frames,
        &model.faces,
        corpus::FPS as f64,
        a.audio.file_name().and_then(|n| n.to_str()),
    )?;
    if a.obj {
        let dir = a.out.join("obj");
        std::fs::create_dir_all(&dir)?;
        for (t, f) in first.chunks_exact(v * 3).enumerate() {
            flame::mesh::write_obj(&dir.join(format!("{t:05}.obj")), f, &model.faces)?;
        }
    }
    if a.video {
        crate::render_cmd::render_video(
            first,
            frames,
            &model,
            &a.out.join("face.mp4"),
            Some(&a.audio),
        )?;
    }
    let duration = frames as f64 / corpus::FPS as f64;
    println!(
        "{frames} frames ({duration:.2} s of audio), {} sample(s): generation {gen_s:.2} s = real-time factor {:.3} (total {:.1} s)",
        a.samples,
        gen_s / duration / a.samples as f64,
        started.elapsed().as_secs_f64()
    );
    println!(
        "wrote {}, {}, {}",
        params_path.display(),
        verts_path.display(),
        glb_path.display()
    );
    Ok(())
}
