//! Generation from a run: speech + a sentence about emotion → animated face (parameters,
//! vertices, OBJ sequence, .glb rig, MP4), any audio length, windowed with cross-fade.
//! What `cli generate` does; `eval` measures the same generator.

use std::path::PathBuf;
use std::time::Instant;

use flame::FlameLayer;
use flame::npy::NpyArray;

use crate::bail;
use crate::error::{Context, Result};
use crate::run::RunChoice;
use crate::service::{KeyedText, Service, Windowing};

/// What to generate: the `cli generate` flags (the type doubles as their argument group).
#[derive(clap::Args, Clone, Debug)]
pub struct GenerateRequest {
    /// Speech: WAV, FLAC, MP3, M4A/AAC, Ogg Vorbis; any rate and channel count.
    #[arg(long)]
    pub audio: PathBuf,
    /// The emotion sentence, e.g. "A woman feels furious.". Repeat it with times in seconds
    /// for emotion that changes over time: `--text "A man feels calm.@0" --text "A man feels
    /// furious.@2.5"` (the conditioning is interpolated between keys, frame by frame).
    #[arg(long, required = true)]
    pub text: Vec<String>,
    /// A training subject id (its identity one-hot); unknown ids use the zero vector.
    #[arg(long)]
    pub subject: Option<String>,
    /// Sampled generations: sample k is drawn with seed SEED + k.
    #[arg(long, default_value_t = 1)]
    pub samples: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub run: RunChoice,
    /// FLAME model (default: the synthetic head in data/).
    #[arg(long)]
    pub flame: Option<PathBuf>,
    /// Shape (300,) .npy for the vertices (default zeros).
    #[arg(long)]
    pub shape: Option<PathBuf>,
    /// Also write the vertices, OUT/verts.npy ((T, V, 3), or (S, T, V, 3)), decoded and
    /// written in chunks (an hour of speech is ~5 GB of vertices: off by default).
    #[arg(long)]
    pub verts: bool,
    /// Also write one OBJ per frame (first sample) under OUT/obj/.
    #[arg(long)]
    pub obj: bool,
    /// Also render OUT/face.mp4 with the audio (needs ffmpeg).
    #[arg(long)]
    pub video: bool,
    #[command(flatten)]
    pub windowing: Windowing,
    /// Also solve blendshape weights of this rig for the first sample (a folder of OBJ targets
    /// or a .glb with morph targets, in the FLAME model's topology): OUT/weights.json,
    /// weights_livelink.csv, blendshapes.glb.
    #[arg(long)]
    pub targets: Option<PathBuf>,
    /// Also stream the solved ARKit weights (of --targets with ARKit names) to Unreal's Live
    /// Link as the Live Link Face app does, UDP to HOST:PORT (Unreal listens on 11111), at the
    /// audio's clock; the blendshape outputs are then written at --livelink-fps too.
    #[arg(long, value_name = "HOST:PORT")]
    pub livelink: Option<String>,
    /// The Live Link subject name Unreal shows.
    #[arg(long, default_value = LIVELINK_NAME)]
    pub livelink_subject: String,
    #[arg(long, default_value = LIVELINK_NAME)]
    pub livelink_device_id: String,
    /// Live Link frame rate: 30 or 60 (the app's rates).
    #[arg(long, default_value_t = LIVELINK_FPS)]
    pub livelink_fps: u32,
    /// Generate with a Table 1 baseline trained beside the run instead of vqface, in FLAME
    /// parameters: `probtalk3d` (its 53 scaled parameters, `RUN/baselines/probtalk3d-params53/`)
    /// or the 103-parameter port of `faceformer`, `codetalker`, `facediffuser`
    /// (`RUN/baselines/NAME-params/`), trained by `train --model NAME --space …` or `eval
    /// --baselines`. FaceFormer and CodeTalker have no emotion input (the sentence is not
    /// used) and are deterministic; FaceDiffuser and ProbTalk3D take the emotion and
    /// intensity the sentence's emotion words name, and sample.
    #[arg(long)]
    pub baseline: Option<String>,
    /// For an emotion-conditioned baseline: the emotion label `NAME` or `NAME:LEVEL` (level
    /// 1–3) instead of the one the sentence's words name.
    #[arg(long)]
    pub emotion: Option<String>,
}

/// The default Live Link subject name and device id.
pub const LIVELINK_NAME: &str = "vqface";
/// The default Live Link frame rate.
pub const LIVELINK_FPS: u32 = 60;

/// Frames decoded to vertices at a time (bounded memory for any length).
const DECODE_CHUNK: usize = 256;

/// Most samples one `generate` call writes.
pub const MAX_SAMPLES: usize = 100;

/// What one generation wrote.
#[derive(Debug, Clone)]
pub struct Generated {
    pub frames: usize,
    pub samples: usize,
    /// Seconds spent in the generator (speech and text encoders excluded).
    pub generation_s: f64,
    pub total_s: f64,
    pub written: Vec<PathBuf>,
}

/// The audio file's speech features as `train` and `eval` compute them (through the feature
/// cache) and its face frame count, after checking the sentences' key times against it.
fn encode_audio(
    service: &Service,
    audio: &std::path::Path,
    texts: &[KeyedText],
) -> Result<(usize, Vec<f32>)> {
    let samples = speech::load_16k(audio)?.samples;
    let frames = Service::check_audio(&samples, &audio.display().to_string())?;
    crate::service::check_key_times(texts, frames)?;
    Ok((frames, service.features(&samples, frames, true)?))
}

/// What `generate` writes to `params.npy` for vqface, `(samples × frames × 103)` values with
/// the frame count, without writing anything: the Python package's `Model.generate`.
pub fn params(
    run: &std::path::Path,
    audio: &std::path::Path,
    text: &[String],
    subject: Option<&str>,
    samples: usize,
    seed: u64,
) -> Result<(usize, Vec<f32>)> {
    if !(1..=MAX_SAMPLES).contains(&samples) {
        bail!("samples={samples}: 1 to {MAX_SAMPLES}");
    }
    let texts = text
        .iter()
        .map(|t| KeyedText::parse(t))
        .collect::<Result<Vec<_>>>()?;
    crate::service::check_texts(&texts)?;
    let service = Service::load(run, Windowing::default())?;
    let (frames, feats) = encode_audio(&service, audio, &texts)?;
    let condition = service.condition(&texts)?;
    let ids = service.identity(subject, false)?;
    let params = service
        .generate_features(&feats, frames, &ids, &condition, samples, seed)?
        .concat();
    crate::service::check_finite(&params, run)?;
    Ok((frames, params))
}

/// A baseline ready to generate, with the emotion and intensity it is given (if it takes one).
type LoadedBaseline = (crate::baselines::Baseline, Option<(corpus::Emotion, u8)>);

/// The `--baseline` trained beside `run` with the emotion it will be given, loaded (and
/// checked) before any audio is encoded; `None` for vqface.
fn load_baseline(
    a: &GenerateRequest,
    run: &std::path::Path,
    service: &Service,
    texts: &[KeyedText],
) -> Result<Option<LoadedBaseline>> {
    let Some(name) = a.baseline.as_deref() else {
        return Ok(None);
    };
    let m = crate::baselines::for_generation(
        run,
        name,
        a.samples,
        service.generator.speech_dim(),
        &service.device,
    )?;
    let emotion = crate::baselines::generation_emotion(name, a.emotion.as_deref(), texts)?;
    let label = crate::baselines::label(name, m.space);
    match emotion {
        Some((e, level)) => eprintln!("{label}: emotion {} at intensity {level}", e.name()),
        None => eprintln!("{label}: no emotion input, the sentence is not used"),
    }
    Ok(Some((m, emotion)))
}

/// `t`'s blendshape weights of the first sample's vertices, written under `out` (at the
/// Live Link rate when streaming) and streamed to Live Link; the paths written.
fn blendshapes(
    t: &retarget::Targets,
    verts: &[f32],
    out: &std::path::Path,
    livelink: Option<&retarget::livelink::Target>,
) -> Result<Vec<PathBuf>> {
    let mut solved = retarget::Solver::new(t, 0.0).solve_sequence(t, verts, corpus::FPS as f64)?;
    if let Some(target) = livelink {
        solved = solved.resampled(target.fps as f64);
        retarget::arkit_columns(&solved.names)?; // checked before anything is written
    }
    eprintln!(
        "blendshapes: {} weights per frame, fit RMS error {:.3e} m",
        solved.names.len(),
        solved.rms_error
    );
    let written = retarget::write_outputs(&solved, t, out)?;
    if let Some(target) = livelink {
        eprintln!(
            "Live Link: {} frames at {} fps to {} as {:?} ({:.1} s)",
            solved.frames,
            target.fps,
            target.addr,
            target.subject,
            solved.frames as f64 / target.fps as f64
        );
        retarget::livelink::stream(&solved, target)?;
    }
    Ok(written)
}

/// The Live Link target of `--livelink`, checked before any work: it streams the weights of
/// `--targets`.
fn livelink_target(a: &GenerateRequest) -> Result<Option<retarget::livelink::Target>> {
    let Some(addr) = &a.livelink else {
        crate::run::refuse_unread(
            &[
                ("--livelink-subject", a.livelink_subject != LIVELINK_NAME),
                (
                    "--livelink-device-id",
                    a.livelink_device_id != LIVELINK_NAME,
                ),
                ("--livelink-fps", a.livelink_fps != LIVELINK_FPS),
            ],
            "without --livelink",
        )?;
        return Ok(None);
    };
    if a.targets.is_none() {
        bail!(
            "--livelink streams blendshape weights: give --targets (a rig with ARKit-named \
             targets, e.g. JawOpen)"
        );
    }
    Ok(Some(retarget::livelink::Target::new(
        addr,
        &a.livelink_subject,
        &a.livelink_device_id,
        a.livelink_fps,
    )?))
}

/// The files a generation writes into its folder (besides `obj/NNNNN.obj`).
pub const OUTPUT_FILES: [&str; 7] = [
    "params.npy",
    "verts.npy",
    "face.glb",
    "face.mp4",
    "weights.json",
    "weights_livelink.csv",
    "blendshapes.glb",
];

/// Removes what an earlier generation wrote into `out` (the names of [`OUTPUT_FILES`] and
/// `obj/NNNNN.obj`), so the folder holds this generation's outputs only: a stale `verts.npy`
/// or OBJ sequence beside new parameters would be taken for this one's. Other files stay.
fn clear_earlier_outputs(out: &std::path::Path) -> Result<()> {
    let mut removed = 0;
    for name in OUTPUT_FILES {
        let p = out.join(name);
        if p.is_file() {
            std::fs::remove_file(&p).with_context(|| format!("removing {}", p.display()))?;
            removed += 1;
        }
    }
    let obj = out.join("obj");
    if obj.is_dir() {
        for e in std::fs::read_dir(&obj).with_context(|| format!("reading {}", obj.display()))? {
            let p = e
                .with_context(|| format!("reading {}", obj.display()))?
                .path();
            let stem = p.file_stem().and_then(|s| s.to_str()).unwrap_or("");
            let numbered = stem.len() == 5 && stem.bytes().all(|b| b.is_ascii_digit());
            if numbered && p.extension().is_some_and(|e| e == "obj") {
                std::fs::remove_file(&p).with_context(|| format!("removing {}", p.display()))?;
                removed += 1;
            }
        }
        // Only an emptied folder goes; one holding the user's own files stays.
        let _ = std::fs::remove_dir(&obj);
    }
    if removed > 0 {
        eprintln!(
            "{}: removed {removed} outputs of an earlier generation",
            out.display()
        );
    }
    Ok(())
}

/// Generates as the request says and writes its outputs under `a.out`.
pub fn generate(a: &GenerateRequest) -> Result<Generated> {
    let started = Instant::now();
    if !(1..=MAX_SAMPLES).contains(&a.samples) {
        bail!(
            "--samples {}: 1 to {MAX_SAMPLES} (each sample's vertices are kept in memory)",
            a.samples
        );
    }
    if a.emotion.is_some() && a.baseline.is_none() {
        bail!(
            "--emotion is the label of an emotion-conditioned --baseline (facediffuser, \
             probtalk3d); vqface reads the emotion from the sentence (--text)"
        );
    }
    let texts = a
        .text
        .iter()
        .map(|t| KeyedText::parse(t))
        .collect::<Result<Vec<_>>>()?;
    crate::service::check_texts(&texts)?;
    let livelink = livelink_target(a)?;
    let run = a.run.resolve()?;
    let service = Service::load(&run, a.windowing)?;
    // A baseline is loaded (and checked) before any audio is encoded.
    let baseline = load_baseline(a, &run, &service, &texts)?;
    let targets = match &a.targets {
        Some(t) => {
            let t = retarget::Targets::load(t)?;
            Some(t)
        }
        None => None,
    };
    // The FLAME model and shape are checked before any audio is encoded.
    let model = crate::assets::load_flame(a.flame.as_deref())?;
    let shape = match &a.shape {
        Some(p) => crate::assets::read_shape(p, model.n_shape)?,
        None => vec![0.0; model.n_shape.min(300)],
    };
    let (frames, feats) = encode_audio(&service, &a.audio, &texts)?;
    let condition = service.condition(&texts)?;
    let ids = service.identity(a.subject.as_deref(), false)?;
    let gen_started = Instant::now();
    let params: Vec<f32> = match &baseline {
        None => service
            .generate_features(&feats, frames, &ids, &condition, a.samples, a.seed)?
            .concat(),
        Some((m, emotion)) => {
            let cond = crate::baselines::condition(&m.name, ids.clone(), *emotion);
            m.generate(&feats, frames, &cond, a.samples, a.seed)?
                .concat()
        }
    };
    let gen_s = gen_started.elapsed().as_secs_f64();
    crate::service::check_finite(&params, &run)?;
    let device = service.device.clone();
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    clear_earlier_outputs(&a.out)?;
    let layer = FlameLayer::new(&model, &device);
    let per = frames * corpus::FRAME_DIM;
    let v = model.n_verts;
    let pshape = if a.samples == 1 {
        vec![frames, corpus::FRAME_DIM]
    } else {
        vec![a.samples, frames, corpus::FRAME_DIM]
    };
    let params_path = a.out.join("params.npy");
    let mut written = vec![params_path.clone()];
    // Vertices are decoded DECODE_CHUNK frames at a time and streamed to their outputs, so
    // memory does not grow with the audio's length.
    let decode = |sample: &[f32], range: std::ops::Range<usize>| -> Result<Vec<f32>> {
        let p = &sample[range.start * corpus::FRAME_DIM..range.end * corpus::FRAME_DIM];
        Ok(layer.decode_sequence_host(p, &shape)?)
    };
    if a.verts {
        let vshape = if a.samples == 1 {
            vec![frames, v, 3]
        } else {
            vec![a.samples, frames, v, 3]
        };
        let path = a.out.join("verts.npy");
        let mut w = flame::npy::NpyStreamWriter::create(&path, vshape)?;
        for sample in params.chunks_exact(per) {
            for start in (0..frames).step_by(DECODE_CHUNK) {
                w.push(&decode(sample, start..(start + DECODE_CHUNK).min(frames))?)?;
            }
        }
        w.finish()?;
        written.push(path);
    }
    let first = &params[..per];
    // The .glb is a rig: the expression components and the jaw's pose correctives as morph
    // targets, the joints skinned, the animation as weights and a jaw rotation per frame.
    let glb_path = a.out.join("face.glb");
    let glb = crate::assets::rig_glb(
        &model,
        &shape,
        first,
        frames,
        a.audio.file_name().and_then(|n| n.to_str()),
    )?;
    render::glb::write_bytes(&glb_path, &glb)?;
    drop(glb);
    written.push(glb_path);
    if a.obj {
        let dir = a.out.join("obj");
        std::fs::create_dir_all(&dir)?;
        for start in (0..frames).step_by(DECODE_CHUNK) {
            let end = (start + DECODE_CHUNK).min(frames);
            let chunk = decode(first, start..end)?;
            for (i, f) in chunk.chunks_exact(v * 3).enumerate() {
                flame::mesh::write_obj(
                    &dir.join(format!("{:05}.obj", start + i)),
                    f,
                    &model.faces,
                )?;
            }
        }
        written.push(dir);
    }
    if let Some(t) = &targets {
        if t.n_verts() != v {
            bail!(
                "{}: the targets have {} vertices, the FLAME model {v}",
                a.targets
                    .as_ref()
                    .map(|p| p.display().to_string())
                    .unwrap_or_default(),
                t.n_verts()
            );
        }
        let mut verts = Vec::with_capacity(frames * v * 3);
        for start in (0..frames).step_by(DECODE_CHUNK) {
            verts.extend(decode(first, start..(start + DECODE_CHUNK).min(frames))?);
        }
        written.extend(blendshapes(t, &verts, &a.out, livelink.as_ref())?);
    }
    if a.video {
        let path = a.out.join("face.mp4");
        render::video::render_mesh_video(
            &|range| decode(first, range),
            frames,
            &model.faces,
            &model.v_template,
            crate::assets::face_paint(&model, a.flame.as_deref()),
            &path,
            Some(&a.audio),
        )?;
        eprintln!("wrote {}", path.display());
        written.push(path);
    }
    NpyArray::from_f32(pshape, params).write(&params_path)?;
    Ok(Generated {
        frames,
        samples: a.samples,
        generation_s: gen_s,
        total_s: started.elapsed().as_secs_f64(),
        written,
    })
}
