//! Does the face stay still when nobody speaks? 60 s of digital silence and of low-level white
//! noise, generated under each test clip's condition (subject and sentence), against the
//! generated jaw's motion on the test clips' speech; and whether the mouth stays at rest: within
//! [`REST_TOLERANCE`] of the condition's rest jaw (the ground truth's jaw opening at the test
//! clip's last frame, where the corpus's rule puts silence and the rest pose, the emotion's
//! own jaw offset included).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;

/// Seconds of each quiet input.
pub const QUIET_SECONDS: usize = 60;
/// The noise's RMS level in dBFS (a quiet room through a laptop microphone).
pub const NOISE_DBFS: f64 = -50.0;
/// How far from the rest jaw a frame still counts as at rest (rad; about a third of the
/// ground truth's jaw std on speech).
pub const REST_TOLERANCE: f64 = 0.01;

/// One quiet input's figures, over the test clips' conditions.
#[derive(Debug, Clone, Serialize)]
pub struct Quiet {
    pub input: String,
    /// Mean over the conditions of the generated jaw opening's standard deviation (rad).
    pub jaw_std: f64,
    /// `jaw_std` over the generated jaw's per-clip standard deviation on the test speech.
    pub jaw_std_ratio: f64,
    /// Mean and 95th percentile of the generated jaw opening over all frames (rad).
    pub jaw_mean: f64,
    pub jaw_p95: f64,
    /// Mean over the conditions of |mean generated jaw − the condition's rest jaw| (rad).
    pub rest_gap: f64,
    /// Share of frames within [`REST_TOLERANCE`] of their condition's rest jaw.
    pub at_rest_share: f64,
}

/// What [`silence`] measured.
#[derive(Debug, Clone, Serialize)]
pub struct Silence {
    pub conditions: usize,
    pub seconds: usize,
    /// Mean over the test clips of the generated jaw opening's standard deviation (rad).
    pub speech_jaw_std: f64,
    /// The ground truth's, alike.
    pub truth_jaw_std: f64,
    /// The conditions' rest jaw openings (rad), min and max.
    pub rest_range: (f64, f64),
    pub rest_tolerance: f64,
    pub quiet: Vec<Quiet>,
}

/// The quiet inputs: digital silence, and seeded white noise (uniform samples) of RMS
/// [`NOISE_DBFS`].
fn quiet_inputs() -> Vec<(String, Vec<f32>)> {
    let n = QUIET_SECONDS * corpus::SAMPLE_RATE as usize;
    // Uniform on [−a, a] has RMS a / √3.
    let a = (10f64.powf(NOISE_DBFS / 20.0) * 3f64.sqrt()) as f32;
    let mut rng = ChaCha8Rng::seed_from_u64(0x0511_32ce);
    let noise = (0..n).map(|_| rng.gen_range(-a..a)).collect();
    vec![
        ("digital silence".into(), vec![0.0; n]),
        (format!("white noise at {NOISE_DBFS} dBFS"), noise),
    ]
}

/// The jaw opening channel of `(T, 103)` parameters.
pub(super) fn jaw(params: &[f32]) -> Vec<f64> {
    metrics::sync::channel(params, FRAME_DIM, JAW_OPEN)
}

/// Clip `c`'s rest jaw: its ground truth's jaw opening at its last frame.
pub(super) fn rest_jaw(cx: &EvalContext<'_>, c: usize) -> f64 {
    jaw(&cx.data.faces[c]).last().copied().unwrap_or(0.0)
}

/// The 60 s studies of a run, with one sample per condition (seeded as `eval`'s clips).
pub(super) fn silence(cx: &EvalContext<'_>) -> Result<Silence> {
    let clips = &cx.data.split.test;
    if clips.is_empty() {
        bail!("the split has no test clips for the silence study");
    }
    let (_, enc) = crate::encoders::speech_encoder(
        cx.cfg.speech,
        cx.cfg.speech_weights.as_deref(),
        &cx.device,
    )?;
    let mut speech = (Vec::new(), Vec::new());
    for &c in clips {
        let first = generate(cx, c, &cx.data.speech[c], cx.data.frames[c])?;
        speech.0.push(metrics::sync::std(&jaw(&first)));
        speech.1.push(metrics::sync::std(&jaw(&cx.data.faces[c])));
    }
    let speech_jaw_std = mean(&speech.0);
    let rests: Vec<f64> = clips.iter().map(|&c| rest_jaw(cx, c)).collect();
    let frames = QUIET_SECONDS * corpus::FPS as usize;
    let mut quiet = Vec::new();
    for (input, audio) in quiet_inputs() {
        let feats = enc.encode_frames(&audio, frames)?.data;
        let (mut stds, mut gaps, mut all) = (Vec::new(), Vec::new(), Vec::new());
        let mut at_rest = 0;
        for (&c, &rest) in clips.iter().zip(&rests) {
            let j = jaw(&generate(cx, c, &feats, frames)?);
            stds.push(metrics::sync::std(&j));
            gaps.push((mean(&j) - rest).abs());
            at_rest += j
                .iter()
                .filter(|&&x| (x - rest).abs() <= REST_TOLERANCE)
                .count();
            all.extend(j);
        }
        let jaw_std = mean(&stds);
        all.sort_by(f64::total_cmp);
        quiet.push(Quiet {
            input,
            jaw_std,
            jaw_std_ratio: jaw_std / speech_jaw_std.max(1e-12),
            jaw_mean: mean(&all),
            jaw_p95: all[(all.len() * 95 / 100).min(all.len() - 1)],
            rest_gap: mean(&gaps),
            at_rest_share: at_rest as f64 / all.len() as f64,
        });
    }
    Ok(Silence {
        conditions: clips.len(),
        seconds: QUIET_SECONDS,
        speech_jaw_std,
        truth_jaw_std: mean(&speech.1),
        rest_range: rests
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |r, &x| {
                (r.0.min(x), r.1.max(x))
            }),
        rest_tolerance: REST_TOLERANCE,
        quiet,
    })
}

/// The first sample for clip `c`'s condition on `speech` features, seeded as its clip.
pub(super) fn generate(
    cx: &EvalContext<'_>,
    c: usize,
    speech: &[f32],
    frames: usize,
) -> Result<Vec<f32>> {
    let seed = pipeline::clip_seed(cx.a.seed, &cx.data.corpus.clips()[c].name);
    generate_seeded(cx, c, speech, frames, seed)
}

/// The first sample for clip `c`'s condition (its subject and evaluation sentence) on
/// `speech` features, from `seed`.
pub(super) fn generate_seeded(
    cx: &EvalContext<'_>,
    c: usize,
    speech: &[f32],
    frames: usize,
    seed: u64,
) -> Result<Vec<f32>> {
    let meta = &cx.data.corpus.clips()[c];
    let ids = pipeline::identity_vector(&cx.cfg, Some(&meta.subject));
    let request = vqvae2::Request {
        speech,
        frames,
        identity: &ids,
        text: vqvae2::TextInput::Clip(&cx.data.text_variants[c][0]),
    };
    let mut out = (cx.generator)
        .generate(&request, 1, seed, &cx.device)
        .with_context(|| meta.name.clone())?;
    Ok(out.swap_remove(0))
}

pub(super) fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len().max(1) as f64
}

/// The study as a short markdown table.
pub fn silence_text(s: &Silence) -> String {
    let mut out = format!(
        "Silence ({} s each, one sample under each of {} test conditions; SYNTHETIC): generated \
         jaw std on the test speech {:.4} rad (ground truth {:.4}); the conditions' rest jaw \
         (ground truth, last frame) {:.4} to {:.4} rad\n\n\
         | input | jaw std (rad) | ÷ on speech | jaw mean | jaw p95 | \
         mean gap to rest | frames within {} rad of rest |\n|---|---|---|---|---|---|---|\n",
        s.seconds,
        s.conditions,
        s.speech_jaw_std,
        s.truth_jaw_std,
        s.rest_range.0,
        s.rest_range.1,
        s.rest_tolerance
    );
    for q in &s.quiet {
        out += &format!(
            "| {} | {:.4} | {:.3}× | {:.4} | {:.4} | {:.4} | {:.1} % |\n",
            q.input,
            q.jaw_std,
            q.jaw_std_ratio,
            q.jaw_mean,
            q.jaw_p95,
            q.rest_gap,
            100.0 * q.at_rest_share
        );
    }
    out
}
