//! Generation from a run: speech + a sentence about emotion → animated face (parameters,
//! vertices, OBJ sequence, .glb rig, MP4), any audio length, windowed with cross-fade.
//! What `cli generate` does; `eval` measures the same generator.

use std::path::PathBuf;
use std::time::Instant;

use flame::FlameLayer;

use crate::bail;
use crate::error::{Context, Result};
use crate::run::RunChoice;
use crate::service::{KeyedText, Request, Service, Source, Windowing};

/// What to generate (`cli generate`'s flags are converted into one); [`GenerateRequest::new`]
/// gives the flags' defaults for the rest.
#[derive(Clone, Debug, PartialEq)]
pub struct GenerateRequest {
    /// Speech: WAV, FLAC, MP3, M4A/AAC, Ogg Vorbis; any rate and channel count.
    pub audio: PathBuf,
    /// The emotion sentence, e.g. "A woman feels furious.". Repeat it with times in seconds
    /// for emotion that changes over time: `--text "A man feels calm.@0" --text "A man feels
    /// furious.@2.5"` (the conditioning is interpolated between keys, frame by frame).
    pub text: Vec<String>,
    /// A training subject id (its identity one-hot); unknown ids use the zero vector.
    pub subject: Option<String>,
    /// Sampled generations: sample k is drawn with seed SEED + k.
    pub samples: usize,
    pub seed: u64,
    pub out: PathBuf,
    pub run: RunChoice,
    /// FLAME model (default: the synthetic head in data/).
    pub flame: Option<PathBuf>,
    /// Shape (300,) .npy for the vertices (default zeros).
    pub shape: Option<PathBuf>,
    /// Also write the vertices, OUT/verts.npy ((T, V, 3), or (S, T, V, 3)), decoded and
    /// written in chunks (an hour of speech is ~5 GB of vertices: off by default).
    pub verts: bool,
    /// Also write one OBJ per frame (first sample) under OUT/obj/.
    pub obj: bool,
    /// Also render OUT/face.mp4 with the audio (needs ffmpeg).
    pub video: bool,
    pub windowing: Windowing,
    /// Also solve blendshape weights of this rig for the first sample (a folder of OBJ targets
    /// or a .glb with morph targets, in the FLAME model's topology): OUT/weights.json,
    /// weights_livelink.csv, blendshapes.glb.
    pub targets: Option<PathBuf>,
    /// Also stream the solved ARKit weights (of --targets with ARKit names) to Unreal's Live
    /// Link as the Live Link Face app does, UDP to HOST:PORT (Unreal listens on 11111), at the
    /// audio's clock; the blendshape outputs are then written at --livelink-fps too.
    pub livelink: Option<String>,
    /// The Live Link subject name Unreal shows.
    pub livelink_subject: String,
    pub livelink_device_id: String,
    /// Live Link frame rate: 30 or 60 (the app's rates).
    pub livelink_fps: u32,
    /// Generate with a Table 1 baseline trained beside the run instead of vqface, in FLAME
    /// parameters: `probtalk3d` (its 53 scaled parameters, `RUN/baselines/probtalk3d-params53/`)
    /// or the 103-parameter port of `faceformer`, `codetalker` (`codetalker-nd` samples its
    /// codes), `b-facediffuser`, `facediffuser` (`RUN/baselines/NAME-params/`), trained by
    /// `train --model NAME --space …` or `eval --baselines`. FaceFormer, CodeTalker(-ND) and
    /// B-FaceDiffuser have no emotion input (the sentence is not used); FaceFormer and
    /// CodeTalker are deterministic; FaceDiffuser and ProbTalk3D take the emotion and
    /// intensity the sentence's emotion words name; the others sample.
    pub baseline: Option<crate::baselines::BaselineKind>,
    /// For an emotion-conditioned baseline: the emotion label `NAME` or `NAME:LEVEL` (level
    /// 1–3) instead of the one the sentence's words name.
    pub emotion: Option<String>,
}

impl GenerateRequest {
    /// `audio` with the sentence keys `text` into `out`, one sample of seed 0 from the newest
    /// run under `runs/`, parameters only.
    pub fn new(audio: PathBuf, text: Vec<String>, out: PathBuf) -> Self {
        Self {
            audio,
            text,
            subject: None,
            samples: 1,
            seed: 0,
            out,
            run: RunChoice::default(),
            flame: None,
            shape: None,
            verts: false,
            obj: false,
            video: false,
            windowing: Windowing::default(),
            targets: None,
            livelink: None,
            livelink_subject: LIVELINK_NAME.into(),
            livelink_device_id: LIVELINK_NAME.into(),
            livelink_fps: LIVELINK_FPS,
            baseline: None,
            emotion: None,
        }
    }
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
        let sent = retarget::livelink::stream(&solved, target)?;
        eprintln!(
            "Live Link: {} frames sent, each after its time on the audio's clock by p99 {:.2} ms, \
             max {:.2} ms",
            sent.frames,
            sent.late_ms(0.99),
            sent.max_late_ms()
        );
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

/// Refuses flags that do not go together, before anything is loaded.
fn check_flags(a: &GenerateRequest) -> Result<()> {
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
    Ok(())
}

/// Generates as the request says and writes its outputs under `a.out`.
pub fn generate(a: &GenerateRequest) -> Result<Generated> {
    let started = Instant::now();
    check_flags(a)?;
    let texts = KeyedText::parse_all(&a.text)?;
    let livelink = livelink_target(a)?;
    let run = a.run.resolve()?;
    let mut service = Service::load(&run, a.windowing)?;
    // A baseline is loaded (and checked) before any audio is encoded.
    let baseline = (a.baseline)
        .map(|kind| service.baseline(kind, a.samples))
        .transpose()?;
    let source = match &baseline {
        Some(m) => Source::baseline(m, a.emotion.as_deref(), &texts, a.samples)?,
        None => Source::Vqface,
    };
    if baseline.is_some() {
        eprintln!("{}", source.describe());
    }
    // The FLAME model, shape and targets are checked before any audio is encoded.
    let model = crate::assets::load_flame(a.flame.as_deref())?;
    let out = Outputs {
        a,
        shape: crate::assets::shape_or_default(a.shape.as_deref(), &model)?,
        targets: (a.targets.as_deref())
            .map(|p| crate::assets::load_targets(p, &model))
            .transpose()?,
        layer: FlameLayer::new(&model, &service.device),
        model,
        livelink,
    };
    // Decoded into a temporary file, read by the speech encoder a window at a time: an
    // hour's 230 MB of samples is not held in memory.
    let audio = speech::load_16k_spooled(&a.audio)?;
    let name = a.audio.display().to_string();
    let checked = service.check(Request {
        audio: audio.samples(),
        audio_name: &name,
        texts: &texts,
        subject: a.subject.as_deref(),
        samples: a.samples,
        seed: a.seed,
        cached: true,
        strict_subject: false,
    })?;
    // The sentences are encoded: the text encoder's memory goes before Whisper runs.
    service.release_text_encoder();
    let encoded = service.encode(&checked)?;
    drop(audio);
    let g = service.generate_encoded(&encoded, &source)?;
    // The models and the features are not needed for the outputs (an hour's rig is built
    // beside its 37 MB of parameters): freed first.
    drop((encoded, source));
    drop((baseline, service));
    let written = out.write(&g.samples, g.frames)?;
    Ok(Generated {
        frames: g.frames,
        samples: a.samples,
        generation_s: g.generation_s,
        total_s: started.elapsed().as_secs_f64(),
        written,
    })
}

/// What a generation's outputs are made with, loaded and checked before the audio is
/// encoded.
struct Outputs<'a> {
    a: &'a GenerateRequest,
    model: flame::FlameModel,
    shape: Vec<f32>,
    targets: Option<retarget::Targets>,
    livelink: Option<retarget::livelink::Target>,
    layer: FlameLayer,
}

impl Outputs<'_> {
    /// Vertices of frames `range` of one sample's parameters.
    fn decode(&self, sample: &[f32], range: std::ops::Range<usize>) -> Result<Vec<f32>> {
        let p = &sample[range.start * corpus::FRAME_DIM..range.end * corpus::FRAME_DIM];
        Ok(self.layer.decode_sequence_host(p, &self.shape)?)
    }

    /// The first `frames` vertices of `sample`, decoded [`DECODE_CHUNK`] frames at a time.
    fn chunks(&self, sample: &[f32], frames: usize) -> impl Iterator<Item = Result<Vec<f32>>> {
        (0..frames)
            .step_by(DECODE_CHUNK)
            .map(move |start| self.decode(sample, start..(start + DECODE_CHUNK).min(frames)))
    }

    /// Writes every output the request asks for under `OUT` (`params.npy` last: its presence
    /// marks a complete generation); the paths written.
    fn write(&self, samples: &[Vec<f32>], frames: usize) -> Result<Vec<PathBuf>> {
        let a = self.a;
        std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
        clear_earlier_outputs(&a.out)?;
        let params_path = a.out.join("params.npy");
        let mut written = vec![params_path.clone()];
        if a.verts {
            written.push(self.verts(samples, frames)?);
        }
        let first = &samples[0];
        written.push(self.rig(first, frames)?);
        if a.obj {
            written.push(self.obj(first, frames)?);
        }
        if let Some(t) = &self.targets {
            let mut verts = Vec::with_capacity(frames * self.model.n_verts * 3);
            for chunk in self.chunks(first, frames) {
                verts.extend(chunk?);
            }
            written.extend(blendshapes(t, &verts, &a.out, self.livelink.as_ref())?);
        }
        if a.video {
            written.push(self.video(first, frames)?);
        }
        crate::service::write_params(&params_path, samples, frames)?;
        Ok(written)
    }

    /// `OUT/verts.npy`, streamed in chunks: memory does not grow with the audio's length.
    fn verts(&self, samples: &[Vec<f32>], frames: usize) -> Result<PathBuf> {
        let v = self.model.n_verts;
        let vshape = match self.a.samples {
            1 => vec![frames, v, 3],
            s => vec![s, frames, v, 3],
        };
        let path = self.a.out.join("verts.npy");
        let mut w = flame::npy::NpyStreamWriter::create(&path, vshape)?;
        for sample in samples {
            for chunk in self.chunks(sample, frames) {
                w.push(&chunk?)?;
            }
        }
        w.finish()?;
        Ok(path)
    }

    /// `OUT/face.glb`: a rig, the expression components and the jaw's pose correctives as
    /// morph targets, the joints skinned, the animation as weights and a jaw rotation per
    /// frame.
    fn rig(&self, first: &[f32], frames: usize) -> Result<PathBuf> {
        let path = self.a.out.join("face.glb");
        let name = self.a.audio.file_name().and_then(|n| n.to_str());
        crate::assets::write_rig_glb(&path, &self.model, &self.shape, first, frames, name)?;
        Ok(path)
    }

    /// `OUT/obj/NNNNN.obj`, one per frame of the first sample.
    fn obj(&self, first: &[f32], frames: usize) -> Result<PathBuf> {
        let dir = self.a.out.join("obj");
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let v = self.model.n_verts;
        for (k, chunk) in self.chunks(first, frames).enumerate() {
            for (i, f) in chunk?.chunks_exact(v * 3).enumerate() {
                let path = dir.join(format!("{:05}.obj", k * DECODE_CHUNK + i));
                flame::mesh::write_obj(&path, f, &self.model.faces)?;
            }
        }
        Ok(dir)
    }

    /// `OUT/face.mp4` with the audio (ffmpeg).
    fn video(&self, first: &[f32], frames: usize) -> Result<PathBuf> {
        let path = self.a.out.join("face.mp4");
        render::video::render_mesh_video(
            &|range| self.decode(first, range),
            frames,
            &self.model.faces,
            &self.model.v_template,
            crate::assets::face_paint(&self.model, self.a.flame.as_deref()),
            &path,
            Some(&self.a.audio),
        )?;
        eprintln!("wrote {}", path.display());
        Ok(path)
    }
}
