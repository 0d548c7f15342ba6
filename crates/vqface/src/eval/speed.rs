//! The speed column: real-time factor of generating 10 s of speech, with and without the
//! speech encoder, and the training time.

use super::*;

/// 10 s of speech for the speed column: the first test clip's audio repeated, its features
/// through the run's encoder as `generate` computes them, timed.
pub(super) struct Speeds {
    pub(super) vqface: Speed,
    pub(super) features: Vec<f32>,
    pub(super) subject: String,
    pub(super) emotion: (corpus::Emotion, u8),
    pub(super) identity: Vec<f32>,
    pub(super) text: Vec<f32>,
    pub(super) frames: usize,
    pub(super) encoder_s: f64,
}

impl Speeds {
    pub(super) fn request(&self) -> vqvae2::Request<'_> {
        vqvae2::Request {
            speech: &self.features,
            frames: self.frames,
            identity: &self.identity,
            text: vqvae2::TextInput::Clip(&self.text),
        }
    }
}

/// Median of three timed runs of `f`, in seconds.
pub(super) fn timed<T>(mut f: impl FnMut() -> Result<T>) -> Result<f64> {
    let mut t = Vec::new();
    for _ in 0..3 {
        let start = std::time::Instant::now();
        f()?;
        t.push(start.elapsed().as_secs_f64());
    }
    t.sort_by(f64::total_cmp);
    Ok(t[1])
}

pub(super) const SPEED_SECONDS: f64 = 10.0;

pub(super) fn speed_of(
    s: &Speeds,
    train_minutes: Option<f64>,
    generate: impl FnMut() -> Result<Vec<f32>>,
) -> Result<Speed> {
    let gen_s = timed(generate)?;
    Ok(Speed {
        rtf: gen_s / SPEED_SECONDS,
        rtf_with_speech: (gen_s + s.encoder_s) / SPEED_SECONDS,
        train_minutes,
    })
}

pub(super) fn measure_speeds(cx: &EvalContext<'_>) -> Result<Speeds> {
    let (run, a, cfg, data) = (cx.run, cx.a, &cx.cfg, &cx.data);
    let (generator, device) = (&cx.generator, &cx.device);
    let Some(&c) = data.split.test.first().or(data.split.train.first()) else {
        bail!("no clip to time generation on");
    };
    let meta = &data.corpus.clips()[c];
    let path = data.corpus.audio_path(meta);
    let clip = speech::load_16k(&path).with_context(|| path.display().to_string())?;
    let n = (SPEED_SECONDS * speech::SPEECH_RATE as f64) as usize;
    let audio: Vec<f32> = clip.samples.iter().copied().cycle().take(n).collect();
    let (_, encoder) =
        crate::encoders::speech_encoder(cfg.speech, cfg.speech_weights.as_deref(), device)?;
    let frames = crate::service::Service::frames_of(n);
    let mut features = Vec::new();
    let encoder_s = timed(|| {
        features = encoder.encode_frames(&audio, frames)?.data;
        Ok(())
    })?;
    let mut s = Speeds {
        vqface: Speed {
            rtf: 0.0,
            rtf_with_speech: 0.0,
            train_minutes: crate::baselines::read_timing(run).map(|s| s / 60.0),
        },
        features,
        subject: meta.subject.clone(),
        emotion: (meta.emotion, meta.intensity),
        identity: pipeline::identity_vector(cfg, Some(&meta.subject)),
        text: data.text_variants[c][0].clone(),
        frames,
        encoder_s,
    };
    let seed = pipeline::clip_seed(a.seed, &meta.name);
    let v = speed_of(&s, s.vqface.train_minutes, || {
        Ok(generator.generate(&s.request(), 1, seed, device)?.concat())
    })?;
    s.vqface = v;
    Ok(s)
}
