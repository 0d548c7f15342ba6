//! `cli generate`: speech + a sentence about emotion → animated face.

use std::path::PathBuf;

use anyhow::Result;
use vqface::baselines::BaselineKind;
use vqface::generate::{GenerateRequest, LIVELINK_FPS, LIVELINK_NAME};

use crate::args::{RunArgs, WindowArgs};

/// The `cli generate` flags; their defaults are `GenerateRequest::new`'s (a test checks).
#[derive(clap::Args, Clone, Debug)]
pub struct GenerateArgs {
    /// Speech: WAV, FLAC, MP3, M4A/AAC, Ogg Vorbis; any rate and channel count.
    #[arg(long)]
    audio: PathBuf,
    /// The emotion sentence, e.g. "A woman feels furious.". Repeat it with times in seconds
    /// for emotion that changes over time: `--text "A man feels calm.@0" --text "A man feels
    /// furious.@2.5"` (the conditioning is interpolated between keys, frame by frame).
    #[arg(long, required = true)]
    text: Vec<String>,
    /// A training subject id (its identity one-hot); unknown ids use the zero vector.
    #[arg(long)]
    subject: Option<String>,
    /// Sampled generations: sample k is drawn with seed SEED + k.
    #[arg(long, default_value_t = 1)]
    samples: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    run: RunArgs,
    /// FLAME model (default: the synthetic head in data/).
    #[arg(long)]
    flame: Option<PathBuf>,
    /// Shape (300,) .npy for the vertices (default zeros).
    #[arg(long)]
    shape: Option<PathBuf>,
    /// Also write the vertices, OUT/verts.npy ((T, V, 3), or (S, T, V, 3)), decoded and
    /// written in chunks (an hour of speech is ~5 GB of vertices: off by default).
    #[arg(long)]
    verts: bool,
    /// Also write one OBJ per frame (first sample) under OUT/obj/.
    #[arg(long)]
    obj: bool,
    /// Also render OUT/face.mp4 with the audio (needs ffmpeg).
    #[arg(long)]
    video: bool,
    #[command(flatten)]
    windowing: WindowArgs,
    /// Also solve blendshape weights of this rig for the first sample (a folder of OBJ targets
    /// or a .glb with morph targets, in the FLAME model's topology): OUT/weights.json,
    /// weights_livelink.csv, blendshapes.glb.
    #[arg(long)]
    targets: Option<PathBuf>,
    /// Also stream the solved ARKit weights (of --targets with ARKit names) to Unreal's Live
    /// Link as the Live Link Face app does, UDP to HOST:PORT (Unreal listens on 11111), at the
    /// audio's clock; the blendshape outputs are then written at --livelink-fps too.
    #[arg(long, value_name = "HOST:PORT")]
    livelink: Option<String>,
    /// The Live Link subject name Unreal shows.
    #[arg(long, default_value = LIVELINK_NAME)]
    livelink_subject: String,
    #[arg(long, default_value = LIVELINK_NAME)]
    livelink_device_id: String,
    /// Live Link frame rate: 30 or 60 (the app's rates).
    #[arg(long, default_value_t = LIVELINK_FPS)]
    livelink_fps: u32,
    /// Generate with a Table 1 baseline trained beside the run instead of vqface, in FLAME
    /// parameters: `probtalk3d` (its 53 scaled parameters, `RUN/baselines/probtalk3d-params53/`)
    /// or the 103-parameter port of `faceformer`, `codetalker` (`codetalker-nd` samples its
    /// codes), `b-facediffuser`, `facediffuser` (`RUN/baselines/NAME-params/`), trained by
    /// `train --model NAME --space …` or `eval --baselines`. FaceFormer, CodeTalker(-ND) and
    /// B-FaceDiffuser have no emotion input (the sentence is not used); FaceFormer and
    /// CodeTalker are deterministic; FaceDiffuser and ProbTalk3D take the emotion and
    /// intensity the sentence's emotion words name; the others sample.
    #[arg(
        long,
        value_name = "faceformer|codetalker|codetalker-nd|b-facediffuser|facediffuser|probtalk3d"
    )]
    baseline: Option<BaselineKind>,
    /// For an emotion-conditioned baseline: the emotion label `NAME` or `NAME:LEVEL` (level
    /// 1–3) instead of the one the sentence's words name.
    #[arg(long)]
    emotion: Option<String>,
}

impl From<GenerateArgs> for GenerateRequest {
    fn from(a: GenerateArgs) -> Self {
        Self {
            audio: a.audio,
            text: a.text,
            subject: a.subject,
            samples: a.samples,
            seed: a.seed,
            out: a.out,
            run: a.run.into(),
            flame: a.flame,
            shape: a.shape,
            verts: a.verts,
            obj: a.obj,
            video: a.video,
            windowing: a.windowing.into(),
            targets: a.targets,
            livelink: a.livelink,
            livelink_subject: a.livelink_subject,
            livelink_device_id: a.livelink_device_id,
            livelink_fps: a.livelink_fps,
            baseline: a.baseline,
            emotion: a.emotion,
        }
    }
}

pub fn run(a: GenerateArgs) -> Result<()> {
    let g = vqface::generate::generate(&a.into())?;
    let duration = g.frames as f64 / corpus::FPS as f64;
    println!(
        "{} frames ({duration:.2} s of audio), {} sample(s): generation {:.2} s = real-time factor {:.3} (total {:.1} s)",
        g.frames,
        g.samples,
        g.generation_s,
        g.generation_s / duration / g.samples as f64,
        g.total_s
    );
    let written: Vec<String> = g.written.iter().map(|p| p.display().to_string()).collect();
    println!("wrote {}", written.join(", "));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::args::parse;

    /// The flags' defaults and the library's are one set of values.
    #[test]
    fn the_required_flags_alone_are_the_default_request() {
        let argv = [
            "generate", "--audio", "a.wav", "--text", "A man.", "--out", "o",
        ];
        let want = GenerateRequest::new("a.wav".into(), vec!["A man.".into()], "o".into());
        assert_eq!(GenerateRequest::from(parse::<GenerateArgs>(&argv)), want);
    }
}
