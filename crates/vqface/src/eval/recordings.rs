//! Recordings without 3D ground truth (real human speech): what can be measured of the face
//! is how its jaw follows the audio. Each recording is generated under one test clip's
//! condition (subject and sentence, taken in turn) and measured as the corpus's own test
//! clips are, both their ground truth and the model's output on their audio:
//! - how the jaw opening follows the loudness (the best Pearson correlation over ±160 ms of
//!   lag, [`metrics::loudness::lagged_correlation`]),
//! - whether the mouth is at rest in pauses (leading and trailing silence included): the gap to
//!   the condition's rest jaw (as [`super::silence`]), and the share of pause frames within
//!   [`REST_TOLERANCE`] of it,
//! - how much the jaw moves (its std over time) against its motion on the corpus's audio.

use metrics::loudness::{self, PauseRule};

use super::*;

/// Lags tried between the jaw and the loudness, in frames each way (160 ms at 25 fps).
pub const MAX_LAG: usize = 4;

/// One sequence's figures (a recording, or a corpus clip).
#[derive(Debug, Clone, Serialize)]
pub struct Follow {
    pub frames: usize,
    /// Best Pearson correlation of the jaw opening with the loudness envelope, and its lag
    /// (frames; positive: the jaw moves first). `None` for a constant jaw or loudness.
    pub envelope_r: Option<f64>,
    pub lag: Option<i64>,
    /// Standard deviation over time of the jaw opening (rad).
    pub jaw_std: f64,
    /// Frames inside pauses, the mean |jaw − rest jaw| over them (rad), and the share within
    /// [`REST_TOLERANCE`] (absent without pauses).
    pub pause_frames: usize,
    pub pause_gap: Option<f64>,
    pub pause_at_rest: Option<f64>,
}

/// One recording: where it came from, what it was generated under, what it gave.
#[derive(Debug, Clone, Serialize)]
pub struct Recording {
    pub file: PathBuf,
    pub seconds: f64,
    /// The test clip whose condition it was generated under, that clip's evaluation sentence
    /// and subject, and the sampling seed (so `cli generate` reproduces it).
    pub condition: String,
    pub text: String,
    pub subject: String,
    pub seed: u64,
    pub follow: Follow,
    /// The generated jaw opening per frame (rad).
    pub jaw: Vec<f64>,
    /// The generated parameters `(T, 103)`, kept for the frame strip (not written).
    #[serde(skip)]
    pub params: Vec<f32>,
}

/// A set of sequences' figures: means over the sequences, pause figures pooled over frames.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub sequences: usize,
    pub seconds: f64,
    pub envelope_r: f64,
    /// The median of the best lags (frames).
    pub lag: f64,
    pub jaw_std: f64,
    pub pause_frames: usize,
    pub pause_gap: Option<f64>,
    pub pause_at_rest: Option<f64>,
}

/// What [`recordings`] measured.
#[derive(Debug, Clone, Serialize)]
pub struct Recordings {
    pub rule: PauseRule,
    pub max_lag: usize,
    pub rest_tolerance: f64,
    /// The corpus's test clips: the ground truth on its audio, the model on the same audio.
    pub corpus_truth: Summary,
    pub corpus_generated: Summary,
    /// The recordings, generated.
    pub generated: Summary,
    /// `generated.jaw_std / corpus_generated.jaw_std`.
    pub jaw_std_ratio: f64,
    pub recordings: Vec<Recording>,
}

/// One jaw sequence against its audio (16 kHz) and its rest jaw.
pub fn follow(jaw: &[f64], audio: &[f32], rest: f64, rule: &PauseRule) -> Follow {
    let db = loudness::frame_db(audio, corpus::SAMPLE_RATE, corpus::FPS, jaw.len());
    let env = loudness::envelope(&db, rule);
    let lagged = loudness::lagged_correlation(jaw, &env, MAX_LAG);
    let pause = loudness::pauses(&db, rule);
    let gaps: Vec<f64> = (jaw.iter().zip(&pause))
        .filter(|(_, p)| **p)
        .map(|(j, _)| (j - rest).abs())
        .collect();
    let n = gaps.len();
    Follow {
        frames: jaw.len(),
        envelope_r: lagged.map(|l| l.1),
        lag: lagged.map(|l| l.0),
        jaw_std: metrics::sync::std(jaw),
        pause_frames: n,
        pause_gap: (n > 0).then(|| gaps.iter().sum::<f64>() / n as f64),
        pause_at_rest: (n > 0)
            .then(|| gaps.iter().filter(|&&g| g <= REST_TOLERANCE).count() as f64 / n as f64),
    }
}

/// Means over sequences; pause figures weighted by each sequence's pause frames.
pub fn summary(follows: &[&Follow]) -> Summary {
    let rs: Vec<f64> = follows.iter().filter_map(|f| f.envelope_r).collect();
    let mut lags: Vec<f64> = follows
        .iter()
        .filter_map(|f| f.lag)
        .map(|l| l as f64)
        .collect();
    lags.sort_by(f64::total_cmp);
    let pause_frames: usize = follows.iter().map(|f| f.pause_frames).sum();
    let pooled = |get: fn(&Follow) -> Option<f64>| {
        (pause_frames > 0).then(|| {
            let s: f64 = (follows.iter())
                .filter_map(|f| get(f).map(|v| v * f.pause_frames as f64))
                .sum();
            s / pause_frames as f64
        })
    };
    let frames: usize = follows.iter().map(|f| f.frames).sum();
    Summary {
        sequences: follows.len(),
        seconds: frames as f64 / corpus::FPS as f64,
        envelope_r: mean(&rs),
        lag: lags.get(lags.len() / 2).copied().unwrap_or(0.0),
        jaw_std: mean(&follows.iter().map(|f| f.jaw_std).collect::<Vec<_>>()),
        pause_frames,
        pause_gap: pooled(|f| f.pause_gap),
        pause_at_rest: pooled(|f| f.pause_at_rest),
    }
}

/// The recordings study of a run: `files` (any format `audio` reads, any rate) generated one
/// sample each, beside the corpus's test clips measured alike.
pub(super) fn measure_recordings(cx: &EvalContext<'_>, files: &[PathBuf]) -> Result<Recordings> {
    let clips = &cx.data.split.test;
    if clips.is_empty() {
        bail!("the split has no test clips to take the recordings' conditions from");
    }
    if files.is_empty() {
        bail!("--recordings: no audio files given");
    }
    let rule = PauseRule::default();
    let (truth, generated) = corpus_side(cx, &rule)?;
    let (_, enc) = crate::encoders::speech_encoder(
        cx.cfg.speech,
        cx.cfg.speech_weights.as_deref(),
        &cx.device,
    )?;
    let mut recordings = Vec::new();
    for (i, file) in files.iter().enumerate() {
        let c = clips[i % clips.len()];
        let audio = speech::load_16k(file)?.samples;
        let frames =
            crate::service::Service::check_audio(audio.len(), &file.display().to_string())?;
        let feats = enc.encode_frames(&audio, frames)?.data;
        let name = file.file_stem().map(|s| s.to_string_lossy().to_string());
        let name = name.unwrap_or_else(|| format!("recording{i}"));
        let seed = pipeline::clip_seed(cx.a.seed, &name);
        let params = super::silence::generate_seeded(cx, c, &feats, frames, seed)?;
        let jaw = jaw(&params);
        let meta = &cx.data.corpus.clips()[c];
        recordings.push(Recording {
            file: file.clone(),
            seconds: audio.len() as f64 / corpus::SAMPLE_RATE as f64,
            condition: meta.name.clone(),
            text: cx.data.sentences[c].clone(),
            subject: meta.subject.clone(),
            seed,
            follow: follow(&jaw, &audio, rest_jaw(cx, c), &rule),
            jaw,
            params,
        });
    }
    let g = summary(&recordings.iter().map(|r| &r.follow).collect::<Vec<_>>());
    let corpus_generated = summary(&generated.iter().collect::<Vec<_>>());
    Ok(Recordings {
        rule,
        max_lag: MAX_LAG,
        rest_tolerance: REST_TOLERANCE,
        corpus_truth: summary(&truth.iter().collect::<Vec<_>>()),
        jaw_std_ratio: g.jaw_std / corpus_generated.jaw_std.max(1e-12),
        corpus_generated,
        generated: g,
        recordings,
    })
}

/// The test clips' ground truth and generated jaw, each against the clip's own audio.
fn corpus_side(cx: &EvalContext<'_>, rule: &PauseRule) -> Result<(Vec<Follow>, Vec<Follow>)> {
    let (mut truth, mut generated) = (Vec::new(), Vec::new());
    for &c in &cx.data.split.test {
        let meta = &cx.data.corpus.clips()[c];
        let path = cx.data.corpus.audio_path(meta);
        let audio = speech::load_16k(&path)?.samples;
        let rest = rest_jaw(cx, c);
        truth.push(follow(&jaw(&cx.data.faces[c]), &audio, rest, rule));
        let g = super::silence::generate(cx, c, &cx.data.speech[c], cx.data.frames[c])?;
        generated.push(follow(&jaw(&g), &audio, rest, rule));
    }
    Ok((truth, generated))
}

/// The study as a short markdown table.
pub fn recordings_text(r: &Recordings) -> String {
    let pct = |x: Option<f64>| x.map_or("–".into(), |v| format!("{:.1} %", 100.0 * v));
    let rad = |x: Option<f64>| x.map_or("–".into(), |v| format!("{v:.4}"));
    let mut out = format!(
        "Recordings ({} files, {:.0} s; one sample each under a test clip's condition): the jaw \
         against the loudness (best r over ±{} frames), in pauses (≥ {} frames {} dB under \
         speech, {} frames off each end) and its motion\n\n\
         | source | sequences | seconds | jaw–loudness r | lag (frames) | jaw std (rad) | \
         pause frames | gap to rest (rad) | pause frames at rest |\n\
         |---|---|---|---|---|---|---|---|---|\n",
        r.recordings.len(),
        r.generated.seconds,
        r.max_lag,
        r.rule.min_frames,
        r.rule.below_speech_db,
        r.rule.margin
    );
    for (name, s) in [
        (
            "corpus test clips, ground truth (SYNTHETIC)",
            &r.corpus_truth,
        ),
        (
            "corpus test clips, generated (SYNTHETIC)",
            &r.corpus_generated,
        ),
        ("the recordings, generated", &r.generated),
    ] {
        out += &format!(
            "| {name} | {} | {:.0} | {:.3} | {:+.0} | {:.4} | {} | {} | {} |\n",
            s.sequences,
            s.seconds,
            s.envelope_r,
            s.lag,
            s.jaw_std,
            s.pause_frames,
            rad(s.pause_gap),
            pct(s.pause_at_rest)
        );
    }
    out += &format!(
        "\nJaw std on the recordings ÷ on the corpus's audio (both generated): {:.3}×\n",
        r.jaw_std_ratio
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f(frames: usize, r: Option<f64>, lag: i64, std: f64, pauses: usize, gap: f64) -> Follow {
        Follow {
            frames,
            envelope_r: r,
            lag: r.map(|_| lag),
            jaw_std: std,
            pause_frames: pauses,
            pause_gap: (pauses > 0).then_some(gap),
            pause_at_rest: (pauses > 0).then_some(gap / 10.0),
        }
    }

    /// r and std are means over sequences (a constant one has no r); the pause figures are
    /// weighted by each sequence's pause frames; the lag is the median.
    #[test]
    fn the_summary_pools_pauses_by_frame_and_averages_the_rest() {
        let a = f(50, Some(0.2), -1, 0.01, 2, 0.1);
        let b = f(100, Some(0.6), 2, 0.03, 6, 0.3);
        let c = f(25, None, 0, 0.02, 0, 0.0);
        let s = summary(&[&a, &b, &c]);
        assert_eq!((s.sequences, s.seconds), (3, 7.0));
        assert!((s.envelope_r - 0.4).abs() < 1e-12);
        assert!((s.jaw_std - 0.02).abs() < 1e-12);
        assert_eq!(s.lag, 2.0);
        assert_eq!(s.pause_frames, 8);
        assert!((s.pause_gap.unwrap() - 0.25).abs() < 1e-12);
        assert!((s.pause_at_rest.unwrap() - 0.025).abs() < 1e-12);
        assert_eq!(summary(&[&c]).pause_gap, None);
    }
}
