//! `cli eval --table1 / --table2`: the paper's tables, measured on a run's test split beside
//! the published rows, with Figure-3-style motion heatmaps.

use std::path::{Path, PathBuf};

use corpus::batch::Span;
use corpus::{FRAME_DIM, SplitKind};
use flame::FlameLayer;
use flame::npy::NpyArray;
use metrics::{Evaluator, Report};
use render::{Camera, Image, MeshRenderer, colormap};
use serde::Serialize;
use vqvae2::Variant;

use crate::bail;
use crate::dataset::Prepared;
use crate::error::{Context, Error, Result};
use crate::run::{self as pipeline, RunConfig};

/// How a run is measured: the `cli eval` options (the type doubles as their argument group).
#[derive(clap::Args, Clone, Debug)]
pub struct EvalOptions {
    /// Sampled generations per test clip (MEE, CE and Diversity need ≥ 2; at most 100).
    #[arg(long, default_value_t = 10)]
    pub samples: usize,
    /// Also write each clip's samples as `RUN/eval_samples/CLIP.npy` (S, T, 103).
    #[arg(long)]
    pub save_samples: bool,
    /// Evaluate only the first N test clips.
    #[arg(long)]
    pub max_clips: Option<usize>,
    /// FLAME model (default: the synthetic head in data/) and its region files.
    #[arg(long)]
    pub flame: Option<PathBuf>,
    /// The lip vertex list of --flame, one index a line, for LVE (default: the synthetic
    /// head's).
    #[arg(long)]
    pub lips: Option<PathBuf>,
    /// The upper-face vertex list of --flame, one index a line, for FDD (default: the
    /// synthetic head's).
    #[arg(long)]
    pub upper: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Skip the controllability measurement of --table1 (emotion and identity swaps).
    #[arg(long)]
    pub no_control: bool,
    /// Also measure the baselines (FaceFormer, CodeTalker, FaceDiffuser, ProbTalk3D) on the
    /// same clips by the same protocol, training any that is missing beside the run
    /// (`RUN/baselines/NAME-SPACE/`) on the run's corpus, split and speech features.
    #[arg(long)]
    pub baselines: bool,
    /// Only these baselines (comma-separated; default: all four).
    #[arg(long, value_delimiter = ',')]
    pub baseline_models: Vec<crate::baselines::BaselineKind>,
    /// Recipe for baselines trained by --baselines: `quick` (fits the 2-core machine) or
    /// `paper` (the reference's).
    #[arg(long, default_value = "quick")]
    pub baseline_preset: String,
    /// What the baselines predict: `reference` (each one's representation, BASELINES.md §0.7
    /// rule 1: vertices, ProbTalk3D's 53 scaled parameters; alias `vertices`), `params` (the
    /// 103-parameter port, rule 2) or `both`.
    #[arg(long, default_value = "reference")]
    pub baseline_space: String,
    #[arg(long)]
    pub quiet: bool,
}

impl EvalOptions {
    /// Refuses options that cannot measure anything.
    pub fn check(&self) -> Result<()> {
        if !(1..=100).contains(&self.samples) {
            bail!(
                "--samples {}: 1 to 100 per clip (MEE, CE and Diversity need at least 2)",
                self.samples
            );
        }
        if self.max_clips == Some(0) {
            bail!("--max-clips 0: evaluate at least one clip");
        }
        for m in crate::baselines::BaselineKind::ALL {
            crate::baselines::spaces(m, &self.baseline_space)?;
        }
        if !self.baselines {
            let d: Self = crate::run::flag_defaults();
            let unread = [
                (
                    "--baseline-models",
                    self.baseline_models != d.baseline_models,
                ),
                (
                    "--baseline-preset",
                    self.baseline_preset != d.baseline_preset,
                ),
                ("--baseline-space", self.baseline_space != d.baseline_space),
            ];
            crate::run::refuse_unread(&unread, "without --baselines")?;
        }
        Ok(())
    }
}

/// One row of a table, in SI units.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub model: String,
    pub source: String,
    pub mve: Option<f64>,
    pub lve: Option<f64>,
    pub fdd: Option<f64>,
    pub mee: Option<f64>,
    pub ce: Option<f64>,
    pub diversity: Option<f64>,
    /// Which FDD the `fdd` column holds: `pooled` (the paper's code, m) or `sequence`
    /// (CodeTalker / ProbTalk3D, m²).
    pub fdd_variant: String,
    /// Measured rows also give the per-sequence FDD (m²), comparable with ProbTalk3D's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fdd_sequence: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// Generation and training speed on this machine (measured rows of the test part).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub speed: Option<Speed>,
}

/// What a model costs here: real-time factor of generating 10 s of speech (generation time
/// over audio time), without and with the speech encoder, and its training time.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Speed {
    pub rtf: f64,
    pub rtf_with_speech: f64,
    pub train_minutes: Option<f64>,
}

const PUBLISHED_SOURCE: &str = "published on 3DMEAD";

fn published(model: &str, v: [Option<f64>; 6], note: Option<&str>) -> Row {
    // ProbTalk3D publishes the per-sequence FDD; the paper's rows come from its code (pooled).
    let fdd_variant = match (v[2], model) {
        (None, _) => "–",
        (Some(_), "ProbTalk3D") => "sequence",
        (Some(_), _) => "pooled",
    };
    Row {
        model: model.into(),
        source: PUBLISHED_SOURCE.into(),
        mve: v[0],
        lve: v[1],
        fdd: v[2],
        mee: v[3],
        ce: v[4],
        diversity: v[5],
        fdd_variant: fdd_variant.into(),
        fdd_sequence: None,
        note: note.map(str::to_string),
        speed: None,
    }
}

/// The paper's full model (SPEC.md §7), in both tables.
const PAPER_FULL: [Option<f64>; 6] = [
    Some(6.738e-4),
    Some(5.867e-5),
    Some(1.554e-5),
    Some(5.374e-5),
    Some(4.886e-5),
    Some(2.547e-4),
];

/// SPEC.md §7, Table 1 (metres / m², the reference code's units).
fn published_table1() -> Vec<Row> {
    let n = None;
    let not_built = Some(
        "published number; `eval --table1 --baselines` trains and measures this baseline here",
    );
    vec![
        published("FaceFormer", [n, Some(6.168e-5), n, n, n, n], not_built),
        published(
            "CodeTalker",
            [
                n,
                Some(1.6243e-4),
                n,
                Some(1.2918e-4),
                Some(1.2713e-4),
                Some(1.2901e-3),
            ],
            not_built,
        ),
        published("FaceDiffuser", [n, Some(4.887e-5), n, n, n, n], not_built),
        published(
            "ProbTalk3D",
            [
                Some(7.157e-4),
                Some(6.245e-5),
                Some(5.1e-7),
                Some(5.605e-5),
                Some(5.325e-5),
                Some(3.576e-4),
            ],
            not_built,
        ),
        published("paper, full", PAPER_FULL, None),
    ]
}

/// SPEC.md §7, Table 2.
fn published_table2() -> Vec<Row> {
    vec![
        published("paper, full", PAPER_FULL, None),
        published(
            "paper, without s,t",
            [
                Some(1.0305e-3),
                Some(1.060e-4),
                Some(8.465e-5),
                Some(1.0009e-4),
                Some(8.676e-5),
                Some(3.411e-4),
            ],
            None,
        ),
        published(
            "paper, without Q_top",
            [
                Some(7.118e-4),
                Some(6.707e-5),
                Some(2.021e-5),
                Some(6.430e-5),
                Some(6.054e-5),
                Some(1.315e-4),
            ],
            None,
        ),
        published(
            "paper, without s,t,Q_top",
            [
                Some(1.0417e-3),
                Some(1.0796e-4),
                Some(5.775e-5),
                Some(1.0489e-4),
                Some(9.705e-5),
                Some(1.600e-4),
            ],
            None,
        ),
    ]
}

fn measured(model: &str, source: &str, r: &Report, note: Option<String>) -> Row {
    Row {
        model: model.into(),
        source: source.into(),
        mve: Some(r.mve),
        lve: Some(r.lve),
        fdd: Some(r.fdd_pooled),
        mee: r.mee,
        ce: r.ce,
        diversity: r.diversity,
        fdd_variant: "pooled".into(),
        fdd_sequence: Some(r.fdd_sequence),
        note,
        speed: None,
    }
}

/// Per-vertex running mean/std of motion magnitude `‖v − neutral‖`, for Figure 3.
struct Motion {
    sum: Vec<f64>,
    sq: Vec<f64>,
    n: usize,
}

impl Motion {
    fn new(v: usize) -> Self {
        Self {
            sum: vec![0.0; v],
            sq: vec![0.0; v],
            n: 0,
        }
    }
    fn add(&mut self, verts: &[f32], template: &[f32]) {
        for frame in verts.chunks_exact(template.len()) {
            for (i, (p, q)) in frame
                .chunks_exact(3)
                .zip(template.chunks_exact(3))
                .enumerate()
            {
                let d = (((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2))
                    as f64)
                    .sqrt();
                self.sum[i] += d;
                self.sq[i] += d * d;
            }
            self.n += 1;
        }
    }
    fn mean_std(&self) -> (Vec<f32>, Vec<f32>) {
        let n = self.n.max(1) as f64;
        let mean: Vec<f32> = self.sum.iter().map(|s| (s / n) as f32).collect();
        let std = self
            .sq
            .iter()
            .zip(&self.sum)
            .map(|(q, s)| ((q / n - (s / n).powi(2)).max(0.0)).sqrt() as f32)
            .collect();
        (mean, std)
    }
}

pub struct Measured {
    /// The measured rows of the table (each part: the model, its stage-1 reconstruction, the
    /// mean face).
    pub rows: Vec<Row>,
    motions: Vec<(String, Motion)>,
    template: Vec<f32>,
    pub per_clip: Vec<ClipResult>,
    pub sync: Vec<SyncSummary>,
    pub codes: Vec<CodeSummary>,
    pub control: Option<crate::control::Controllability>,
}

/// Index of the jaw opening (pitch) in a face frame, and of its yaw and roll.
const JAW_OPEN: usize = corpus::FRAME_DIM - 3;

/// Lip sync over one part of the test split, for one source (model sample 0 or the stage-1
/// reconstruction): per-clip Pearson correlation of the jaw opening with the ground truth's
/// over time, and the ratio of their standard deviations, averaged over clips; and the mean
/// over clips of the std over time of jaw yaw and roll (motion the ground truth may not have).
#[derive(Debug, Clone, Serialize)]
pub struct SyncSummary {
    pub part: String,
    pub source: String,
    pub clips: usize,
    pub jaw_correlation: f64,
    /// Share of clips whose correlation is at least 0.8.
    pub correlated_share: f64,
    pub jaw_amplitude: f64,
    pub jaw_side_std: f64,
    pub ground_truth_side_std: f64,
}

/// How the codebooks are used on one part: arg-min codes of the stage-1 encoder on the ground
/// truth, and the codes stage 2 picks with τ sampling; the gap between nearest and
/// second-nearest code (plain distances) of stage 2's latents and the mean probability that τ
/// sampling keeps the nearest code (1 means the samples cannot differ).
#[derive(Debug, Clone, Serialize)]
pub struct CodeSummary {
    pub part: String,
    pub level: String,
    pub codes: usize,
    pub stage1_perplexity: f64,
    pub stage1_used: usize,
    pub stage2_used: usize,
    pub median_gap: f64,
    pub tau: f64,
    pub nearest_probability: f64,
}

#[derive(Default)]
struct SyncAcc {
    corr: Vec<f64>,
    amp: Vec<f64>,
    side: Vec<f64>,
    gt_side: Vec<f64>,
}

impl SyncAcc {
    fn add(&mut self, generated: &[f32], truth: &[f32]) -> metrics::sync::Sync {
        let s = metrics::sync::sync(generated, truth, FRAME_DIM, JAW_OPEN);
        if let Some(c) = s.correlation {
            self.corr.push(c);
        }
        if let Some(a) = s.amplitude {
            self.amp.push(a);
        }
        let side = |seq: &[f32]| {
            (1..3)
                .map(|k| metrics::sync::std(&metrics::sync::channel(seq, FRAME_DIM, JAW_OPEN + k)))
                .fold(0.0f64, f64::max)
        };
        self.side.push(side(generated));
        self.gt_side.push(side(truth));
        s
    }
    fn summary(&self, part: &str, source: &str) -> SyncSummary {
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        SyncSummary {
            part: part.into(),
            source: source.into(),
            clips: self.side.len(),
            jaw_correlation: mean(&self.corr),
            correlated_share: self.corr.iter().filter(|&&c| c >= 0.8).count() as f64
                / self.corr.len().max(1) as f64,
            jaw_amplitude: mean(&self.amp),
            jaw_side_std: mean(&self.side),
            ground_truth_side_std: mean(&self.gt_side),
        }
    }
}

/// One evaluated clip, as `per_clip.json` lists it: `generate --text TEXT --subject SUBJECT
/// --seed SEED --samples SAMPLES` on the clip's audio writes exactly the measured samples.
#[derive(Debug, Clone, Serialize)]
pub struct ClipResult {
    pub clip: String,
    /// `test` (seen subjects, held-out material) or `unseen` (a voice never trained on).
    pub part: String,
    pub subject: String,
    pub emotion: String,
    pub level: u8,
    /// What is spoken.
    pub sentence: String,
    /// The emotion sentence the model was given.
    pub text: String,
    pub seed: u64,
    /// The clip's metrics: `frames`, `samples`, `mve`, `lve`, `fdd_sequence` (the
    /// per-sequence variant, m²: the pooled one exists only over a whole test set), `mee`,
    /// `ce`, `diversity`, as the [`metrics::Evaluator`] that pools them computed them.
    #[serde(flatten)]
    pub metrics: metrics::ClipMetrics,
    /// Lip sync of sample 0: correlation of the jaw opening with the ground truth's over
    /// time, and the ratio of their standard deviations.
    pub jaw_correlation: Option<f64>,
    pub jaw_amplitude: Option<f64>,
}

/// What a split's held-out part measures, in words for the table.
/// The `source` cell of a measured row.
fn part_source(
    cfg: &RunConfig,
    a: &EvalOptions,
    part: &str,
    clips: usize,
    samples: usize,
) -> String {
    let corpus_label = if cfg.synthetic {
        "SYNTHETIC corpus"
    } else {
        "corpus"
    };
    let corpus_name = cfg
        .corpus
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    format!(
        "measured here on {corpus_label} {corpus_name}, {} split, {part}: {} ({clips} clips, {samples} sample{} each; FLAME: {})",
        cfg.split.name(),
        part_label(cfg.split, part),
        if samples == 1 { "" } else { "s" },
        if a.flame.is_none() {
            "synthetic head"
        } else {
            "given model"
        }
    )
}

fn part_label(split: SplitKind, part: &str) -> &'static str {
    match (split, part) {
        (SplitKind::Sentence, "unseen") => "unseen sentences, unseen voice",
        (SplitKind::Sentence, _) => "unseen sentences",
        (SplitKind::Benchmark, _) => "unseen MEAD sentence numbers",
        (SplitKind::Reference, _) => "held-out clips; their sentences also occur in training",
    }
}

/// Measures a run on its held-out clips (the test part, and the unseen-voice part where the
/// split has one): the model through the one [`vqvae2::Generator`], and the stage-1
/// reconstruction and the mean face on the same clips.
fn measure(run: &Path, a: &EvalOptions, with_references: bool, control: bool) -> Result<Measured> {
    let cfg = RunConfig::read(&run.join("run.json"))?;
    let device = vqvae2::device_from_name(&cfg.backend).map_err(Error::msg)?;
    // The checkpoints first: a bad one is reported before minutes of feature extraction.
    let generator = pipeline::load_generator(run, &cfg, &device)
        .with_context(|| format!("loading the model of run {}", run.display()))?;
    let data = Prepared::load(&cfg, run, &device, true, a.quiet)?;
    let model = crate::assets::load_flame(a.flame.as_deref())?;
    let v = model.n_verts;
    let (lips, upper) = crate::assets::regions(a.lips.as_deref(), a.upper.as_deref(), v)?;
    let layer = FlameLayer::new(&model, &device);
    let mut parts = vec![
        ("test", data.split.test.clone()),
        ("unseen", data.split.unseen.clone()),
    ];
    for (_, clips) in &mut parts {
        if let Some(n) = a.max_clips {
            clips.truncate(n);
        }
    }
    parts.retain(|(_, clips)| !clips.is_empty());
    if parts.is_empty() {
        bail!(
            "{}: the {} split has no test clips",
            cfg.corpus.display(),
            cfg.split.name()
        );
    }
    let decode = |params: &[f32], c: usize| -> Result<Vec<f32>> {
        Ok(layer.decode_sequence_host(params, &data.shapes[c])?)
    };
    // Template (SPEC.md §6, used by both FDDs): the mean vertex position over the training
    // set's ground truth, so no test statistic leaks into it.
    let mut template = vec![0.0f64; v * 3];
    let mut n_frames = 0usize;
    for &c in &data.split.train {
        let gt = decode(&data.faces[c], c)?;
        for frame in gt.chunks_exact(v * 3) {
            for (t, x) in template.iter_mut().zip(frame) {
                *t += *x as f64;
            }
            n_frames += 1;
        }
    }
    let template: Vec<f32> = template
        .iter()
        .map(|t| (t / n_frames.max(1) as f64) as f32)
        .collect();
    let new_eval = || Evaluator::new(template.clone(), lips.clone(), upper.clone(), a.seed);
    let mut motions = vec![
        ("ground truth".to_string(), Motion::new(v)),
        (
            format!("vqface {}", cfg.stage1.variant.name()),
            Motion::new(v),
        ),
    ];
    if with_references {
        motions.push(("stage-1 reconstruction".into(), Motion::new(v)));
        motions.push(("mean face".into(), Motion::new(v)));
    }
    let mean_face = data.mean_face();
    let s = a.samples;
    let samples_dir = run.join("eval_samples");
    if a.save_samples {
        std::fs::create_dir_all(&samples_dir)
            .with_context(|| format!("creating {}", samples_dir.display()))?;
    }
    let note = Some(format!(
        "run {}; text {}, speech {}, preset {}, window {}/{}",
        run.display(),
        cfg.text,
        cfg.speech,
        cfg.preset,
        generator.window().0,
        generator.window().1
    ));
    let mut rows = Vec::new();
    let mut per_clip = Vec::new();
    let mut sync = Vec::new();
    let mut codes = Vec::new();
    for (pi, (part, clips)) in parts.iter().enumerate() {
        let (mut e_model, mut e_rec, mut e_mean) = (new_eval()?, new_eval()?, new_eval()?);
        let (mut sync_model, mut sync_rec) = (SyncAcc::default(), SyncAcc::default());
        let mut code_stats = CodeStats::new(&generator);
        let mut stage2_used = [Vec::new(), Vec::new()];
        let bar =
            vqvae2::progress::counter(clips.len(), &format!("evaluating {part} clips"), a.quiet);
        for &c in clips {
            let meta = &data.corpus.clips()[c];
            let t = data.frames[c];
            let gt = decode(&data.faces[c], c)?;
            // Motion (Figure 3, first part only) is measured from the clip's own neutral face
            // (its shape, zero expression and jaw): the figure shows what moves, not how
            // subjects' shapes differ.
            let neutral = if pi == 0 {
                decode(&vec![0.0; FRAME_DIM], c)?
            } else {
                Vec::new()
            };
            let seed = pipeline::clip_seed(a.seed, &meta.name);
            let ids = pipeline::identity_vector(&cfg, Some(&meta.subject));
            let request = vqvae2::Request {
                speech: &data.speech[c],
                frames: t,
                identity: &ids,
                text: vqvae2::TextInput::Clip(&data.text_variants[c][0]),
            };
            let samples = generator
                .generate(&request, s, seed, &device)
                .with_context(|| meta.name.clone())?;
            if a.save_samples {
                let path = samples_dir.join(format!("{}.npy", meta.name));
                NpyArray::from_f32(vec![s, t, FRAME_DIM], samples.concat()).write(&path)?;
            }
            let mut sample_verts = Vec::with_capacity(s);
            for p in &samples {
                sample_verts.push(decode(p, c)?);
            }
            let refs: Vec<&[f32]> = sample_verts.iter().map(Vec::as_slice).collect();
            let m = e_model
                .add_clip(&gt, &refs)
                .with_context(|| meta.name.clone())?;
            let jaw = sync_model.add(&samples[0], &data.faces[c]);
            code_stats.add(&generator, &request, &device, &mut stage2_used);
            per_clip.push(ClipResult {
                clip: meta.name.clone(),
                part: part.to_string(),
                subject: meta.subject.clone(),
                emotion: meta.emotion.to_string(),
                level: meta.intensity,
                sentence: meta.transcript.clone().unwrap_or_default(),
                text: data.sentences[c].clone(),
                seed,
                metrics: m,
                jaw_correlation: jaw.correlation,
                jaw_amplitude: jaw.amplitude,
            });
            if pi == 0 {
                motions[0].1.add(&gt, &neutral);
                motions[1].1.add(&sample_verts[0], &neutral);
            }
            if with_references {
                let span = [Span {
                    clip: c,
                    start: 0,
                    len: t,
                }];
                let b1 = data.stage1_batch(&span, &device);
                let out1 = generator.stage1.forward(&b1);
                code_stats.add_stage1(&out1, t);
                let rec = vqvae2::host(out1.recon);
                sync_rec.add(&rec[..t * FRAME_DIM], &data.faces[c]);
                let rec_v = decode(&rec[..t * FRAME_DIM], c)?;
                e_rec.add_clip(&gt, &[&rec_v])?;
                let mf: Vec<f32> = mean_face
                    .iter()
                    .copied()
                    .cycle()
                    .take(t * FRAME_DIM)
                    .collect();
                let mf_v = decode(&mf, c)?;
                e_mean.add_clip(&gt, &[&mf_v])?;
                if pi == 0 {
                    motions[2].1.add(&rec_v, &neutral);
                    motions[3].1.add(&mf_v, &neutral);
                }
            }
            bar.inc(1);
        }
        bar.finish_and_clear();
        sync.push(sync_model.summary(part, "vqface sample 0"));
        if with_references {
            sync.push(sync_rec.summary(part, "stage-1 reconstruction"));
        }
        codes.extend(code_stats.summary(part, &stage2_used, cfg.stage2.tau));
        let source = part_source(&cfg, a, part, clips.len(), s);
        let suffix = if *part == "unseen" {
            ", unseen voice"
        } else {
            ""
        };
        rows.push(measured(
            &format!("vqface, {}{suffix}", variant_label(cfg.stage1.variant)),
            &source,
            &e_model.finish()?,
            note.clone(),
        ));
        if with_references {
            rows.push(measured(
                &format!("stage-1 reconstruction{suffix}"),
                &source,
                &e_rec.finish()?,
                Some("upper bound of the frozen decoder (sees the ground truth)".into()),
            ));
            rows.push(measured(
                &format!("mean face{suffix}"),
                &source,
                &e_mean.finish()?,
                Some("training mean parameters for every frame".into()),
            ));
        }
    }
    if with_references {
        let speeds = measure_speeds(run, a, &cfg, &data, &generator, &device)?;
        if let Some(r) = rows.iter_mut().find(|r| r.model.starts_with("vqface")) {
            r.speed = Some(speeds.vqface);
        }
        if a.baselines {
            let kinds = crate::baselines::BaselineKind::ALL
                .into_iter()
                .filter(|k| a.baseline_models.is_empty() || a.baseline_models.contains(k));
            for name in kinds {
                for space in crate::baselines::spaces(name, &a.baseline_space)? {
                    let (b_rows, b_sync, model) = measure_baseline(
                        name, space, run, a, &cfg, &data, &parts, &decode, &layer, &new_eval,
                        &device,
                    )?;
                    let first = rows.len();
                    rows.extend(b_rows);
                    sync.extend(b_sync);
                    let minutes =
                        crate::baselines::read_timing(&crate::baselines::dir(run, name, space))
                            .map(|s| s / 60.0);
                    let cond = crate::baselines::condition(
                        name,
                        pipeline::identity_vector(&cfg, Some(&speeds.subject)),
                        Some(speeds.emotion),
                    );
                    // One animation, as vqface's speed is timed (a sampling model's
                    // samples are separate animations).
                    rows[first].speed = Some(speed_of(&speeds, minutes, || {
                        Ok(model
                            .generate(&speeds.features, speeds.frames, &cond, 1, a.seed)?
                            .concat())
                    })?);
                }
            }
        }
    }
    let control = if control && !a.no_control && !data.split.test.is_empty() {
        let c = crate::control::measure(&crate::control::Inputs {
            cfg: &cfg,
            run,
            generator: &generator,
            data: &data,
            decode: &decode,
            template: &template,
            lips: &lips,
            upper: &upper,
            seed: a.seed,
            device: &device,
            quiet: a.quiet,
        })?;
        Some(c)
    } else {
        None
    };
    Ok(Measured {
        rows,
        motions,
        template,
        per_clip,
        sync,
        codes,
        control,
    })
}

/// Parameters `(T, 103)` of clip `c` → its vertices.
type Decode<'a> = dyn Fn(&[f32], usize) -> Result<Vec<f32>> + 'a;

/// 10 s of speech for the speed column: the first test clip's audio repeated, its features
/// through the run's encoder as `generate` computes them, timed.
struct Speeds {
    vqface: Speed,
    features: Vec<f32>,
    subject: String,
    emotion: (corpus::Emotion, u8),
    identity: Vec<f32>,
    text: Vec<f32>,
    frames: usize,
    encoder_s: f64,
}

impl Speeds {
    fn request(&self) -> vqvae2::Request<'_> {
        vqvae2::Request {
            speech: &self.features,
            frames: self.frames,
            identity: &self.identity,
            text: vqvae2::TextInput::Clip(&self.text),
        }
    }
}

/// Median of three timed runs of `f`, in seconds.
fn timed<T>(mut f: impl FnMut() -> Result<T>) -> Result<f64> {
    let mut t = Vec::new();
    for _ in 0..3 {
        let start = std::time::Instant::now();
        f()?;
        t.push(start.elapsed().as_secs_f64());
    }
    t.sort_by(f64::total_cmp);
    Ok(t[1])
}

const SPEED_SECONDS: f64 = 10.0;

fn speed_of(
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

fn measure_speeds(
    run: &Path,
    a: &EvalOptions,
    cfg: &RunConfig,
    data: &Prepared,
    generator: &vqvae2::Generator,
    device: &burn::tensor::Device,
) -> Result<Speeds> {
    let Some(&c) = data.split.test.first().or(data.split.train.first()) else {
        bail!("no clip to time generation on");
    };
    let meta = &data.corpus.clips()[c];
    let path = data.corpus.audio_path(meta);
    let clip = speech::load_16k(&path).with_context(|| path.display().to_string())?;
    let n = (SPEED_SECONDS * speech::SPEECH_RATE as f64) as usize;
    let audio: Vec<f32> = clip.samples.iter().copied().cycle().take(n).collect();
    let (_, encoder) =
        crate::encoders::speech_encoder(&cfg.speech, cfg.speech_weights.as_deref(), device)?;
    let frames = crate::service::Service::frames_of(n);
    let mut features = Vec::new();
    let encoder_s = timed(|| {
        features = encoder.encode(&audio)?.to_frames(frames).data;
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

/// A baseline's rows (one per part), lip sync and the loaded model (for the speed column):
/// trained beside the run first if missing, then generated per clip — one generation for a
/// deterministic model (so no MEE, CE or Diversity, as in the paper), the run's number of
/// samples (seeded per clip as vqface's) for a sampling one — decoded and measured exactly as
/// the vqface rows are.
#[allow(clippy::too_many_arguments)]
fn measure_baseline(
    name: crate::baselines::BaselineKind,
    space: crate::baselines::Space,
    run: &Path,
    a: &EvalOptions,
    cfg: &RunConfig,
    data: &Prepared,
    parts: &[(&str, Vec<usize>)],
    decode: &Decode,
    layer: &FlameLayer,
    new_eval: &dyn Fn() -> std::result::Result<Evaluator, metrics::MetricsError>,
    device: &burn::tensor::Device,
) -> Result<(Vec<Row>, Vec<SyncSummary>, crate::baselines::Baseline)> {
    use crate::baselines::{Output, Space};
    let label = crate::baselines::label(name, space);
    if !crate::baselines::is_trained(run, name, space) {
        eprintln!(
            "training baseline {label} beside {} ({} preset)",
            run.display(),
            a.baseline_preset
        );
        let beside = crate::baselines::Beside {
            run,
            data,
            cfg,
            layer,
            device,
        };
        let t = crate::baselines::train(name, space, &a.baseline_preset, &beside, a.quiet)?;
        eprintln!(
            "{name}: trained in {:.1} min ({})",
            t.seconds / 60.0,
            t.dir.display()
        );
    }
    let model = crate::baselines::Baseline::load(run, name, space, data.speech_dim, device)?;
    let dir = crate::baselines::dir(run, name, space);
    let minutes = crate::baselines::read_timing(&dir).map(|s| s / 60.0);
    let recipe: serde_json::Value = std::fs::read(dir.join("timing.json"))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .unwrap_or_default();
    let section = name.section();
    let representation = match space {
        Space::Vertices => {
            "vertex space (§0.7 rule 1: offsets from the clip's neutral face through this FLAME model)"
        }
        Space::Params => "parameter-space port (§0.7 rule 2: 103 FLAME parameters)",
        Space::Params53 => "its reference representation (§4.1: ψ[0:50] ‖ θ_jaw, min–max scaled)",
    };
    let samples = if model.stochastic() { a.samples } else { 1 };
    let sampling = if model.stochastic() {
        format!("{samples} samples per clip")
    } else {
        "deterministic: 1 generation per clip".to_string()
    };
    let conditions = if name.takes_emotion() {
        "style = identity, emotion and intensity labels"
    } else {
        "identity one-hot, no emotion input"
    };
    let note = Some(format!(
        "baseline trained here: BASELINES.md {section}, {representation}, on the run's speech features ({}, one audio key per frame), {conditions}, {} preset{}; {sampling}; the published row is on 3DMEAD with the reference's speech encoder",
        cfg.speech,
        recipe["preset"].as_str().unwrap_or("?"),
        minutes.map(|m| format!(", {m:.1} min")).unwrap_or_default(),
    ));
    let (mut rows, mut sync) = (Vec::new(), Vec::new());
    for (part, clips) in parts {
        let mut e = new_eval()?;
        let mut acc = SyncAcc::default();
        let bar =
            vqvae2::progress::counter(clips.len(), &format!("{label} on {part} clips"), a.quiet);
        for &c in clips {
            let meta = &data.corpus.clips()[c];
            let cond = crate::baselines::condition(
                name,
                pipeline::identity_vector(cfg, Some(&meta.subject)),
                Some((meta.emotion, meta.intensity)),
            );
            let seed = pipeline::clip_seed(a.seed, &meta.name);
            let t = data.frames[c];
            let gens = model
                .generate(&data.speech[c], t, &cond, samples, seed)
                .with_context(|| meta.name.clone())?;
            if a.save_samples {
                // What `generate --baseline` writes for this clip (params.npy, for a port).
                let d = run
                    .join("eval_samples")
                    .join(format!("{name}-{}", space.name()));
                std::fs::create_dir_all(&d).with_context(|| format!("creating {}", d.display()))?;
                let width = gens[0].len() / t.max(1);
                let shape = if gens.len() == 1 {
                    vec![t, width]
                } else {
                    vec![gens.len(), t, width]
                };
                NpyArray::from_f32(shape, gens.concat())
                    .write(d.join(format!("{}.npy", meta.name)))?;
            }
            let gt = decode(&data.faces[c], c)?;
            let mut verts = Vec::with_capacity(gens.len());
            for (i, p) in gens.iter().enumerate() {
                verts.push(match model.output() {
                    Output::Params => {
                        if i == 0 {
                            // Lip sync of sample 0, as vqface's rows.
                            acc.add(p, &data.faces[c]);
                        }
                        decode(p, c)?
                    }
                    Output::Offsets => {
                        let neutral = decode(&vec![0.0; FRAME_DIM], c)?;
                        p.chunks_exact(neutral.len())
                            .flat_map(|f| f.iter().zip(&neutral).map(|(m, n)| m + n))
                            .collect()
                    }
                });
            }
            let refs: Vec<&[f32]> = verts.iter().map(|v| v.as_slice()).collect();
            e.add_clip(&gt, &refs).with_context(|| meta.name.clone())?;
            bar.inc(1);
        }
        bar.finish_and_clear();
        if model.output() == Output::Params {
            // Lip sync reads the jaw parameter: a vertex-space model has none.
            sync.push(acc.summary(part, &label));
        }
        let suffix = if *part == "unseen" {
            ", unseen voice"
        } else {
            ""
        };
        rows.push(measured(
            &format!("{label}{suffix}"),
            &part_source(cfg, a, part, clips.len(), samples),
            &e.finish()?,
            note.clone(),
        ));
    }
    Ok((rows, sync, model))
}

/// Code usage and distance gaps over one part (see [`CodeSummary`]).
struct CodeStats {
    levels: Vec<(&'static str, usize)>,
    stage1: [Vec<usize>; 2],
    gaps: [Vec<f64>; 2],
    keep: [Vec<f64>; 2],
    tau: f64,
}

impl CodeStats {
    fn new(g: &vqvae2::Generator) -> Self {
        let mut levels = Vec::new();
        if let Some(q) = &g.stage1.quantizers.top {
            levels.push(("top", q.codes()));
        }
        levels.push(("bottom", g.stage1.quantizers.bottom.codes()));
        Self {
            levels,
            stage1: [Vec::new(), Vec::new()],
            gaps: [Vec::new(), Vec::new()],
            keep: [Vec::new(), Vec::new()],
            tau: g.tau,
        }
    }

    fn slot(&self, level: &str) -> usize {
        usize::from(level == "bottom")
    }

    fn add_stage1(&mut self, out: &vqvae2::stage1::Stage1Output, t: usize) {
        let ints = |c: burn::tensor::Tensor<2, burn::tensor::Int>, per: usize| -> Vec<usize> {
            let v: Vec<i64> = c
                .into_data()
                .convert::<i64>()
                .try_into_vec::<i64>()
                .unwrap_or_default();
            v.into_iter()
                .take(t.div_ceil(per))
                .map(|x| x as usize)
                .collect()
        };
        if let Some(c) = out.top_codes.clone() {
            self.stage1[0].extend(ints(c, 16));
        }
        self.stage1[1].extend(ints(out.bottom_codes.clone(), 8));
    }

    /// Stage 2's plain distances to every code at each position of the clip's first window.
    fn add(
        &mut self,
        g: &vqvae2::Generator,
        request: &vqvae2::Request,
        device: &burn::tensor::Device,
        used: &mut [Vec<usize>; 2],
    ) {
        let Ok(levels) = g.code_distances(request, device) else {
            return;
        };
        for (name, k, d) in levels {
            let slot = self.slot(name);
            for row in d.chunks_exact(k.max(1)) {
                let mut order: Vec<usize> = (0..k).collect();
                order.sort_by(|&a, &b| row[a].total_cmp(&row[b]));
                used[slot].push(order[0]);
                if k >= 2 {
                    self.gaps[slot].push((row[order[1]] - row[order[0]]) as f64);
                }
                let z: f64 = row
                    .iter()
                    .map(|&x| (-((x - row[order[0]]) as f64) / self.tau).exp())
                    .sum();
                self.keep[slot].push(1.0 / z);
            }
        }
    }

    fn summary(&self, part: &str, used: &[Vec<usize>; 2], tau: f64) -> Vec<CodeSummary> {
        self.levels
            .iter()
            .map(|&(name, k)| {
                let slot = self.slot(name);
                let mut gaps = self.gaps[slot].clone();
                gaps.sort_by(f64::total_cmp);
                let distinct = |v: &[usize]| {
                    let mut v = v.to_vec();
                    v.sort_unstable();
                    v.dedup();
                    v.len()
                };
                CodeSummary {
                    part: part.into(),
                    level: name.into(),
                    codes: k,
                    stage1_perplexity: vqvae2::quantizer::usage(&self.stage1[slot], k).perplexity,
                    stage1_used: distinct(&self.stage1[slot]),
                    stage2_used: distinct(&used[slot]),
                    median_gap: gaps.get(gaps.len() / 2).copied().unwrap_or(f64::NAN),
                    tau,
                    nearest_probability: self.keep[slot].iter().sum::<f64>()
                        / self.keep[slot].len().max(1) as f64,
                }
            })
            .collect()
    }
}

/// One metric column of a [`Row`].
type Column = fn(&Row) -> Option<f64>;

/// The metrics on which the paper's Table 2 has the full model best.
const ORDER_METRICS: [(&str, Column); 3] =
    [("MVE", |r| r.mve), ("MEE", |r| r.mee), ("CE", |r| r.ce)];

/// `DIR-SUFFIX` beside `dir` (a variant's or a seed's run next to the run it comes from).
fn sibling(dir: &Path, suffix: &str) -> PathBuf {
    let name = dir
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    dir.with_file_name(format!("{name}-{suffix}"))
}

/// The paper's Table 2 order, checked on measured rows of the test part: the full model best
/// on MVE, MEE and CE; removing `s, t` hurts more than removing `Q_top`; and (ours) the
/// variant without `s, t` beats the mean face, i.e. the codes carry the speech.
fn table2_order(rows: &[Row]) -> String {
    let find = |name: &str| rows.iter().find(|r| r.model == name);
    let variants: Vec<&Row> = Variant::ALL
        .iter()
        .filter_map(|v| find(&format!("vqface, {}", variant_label(*v))))
        .collect();
    let mut lines = Vec::new();
    let yes = |b: bool| if b { "yes" } else { "**no**" };
    for (metric, get) in ORDER_METRICS {
        let best = variants
            .iter()
            .filter_map(|r| get(r).map(|v| (v, r.model.as_str())))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        if let Some((v, who)) = best {
            lines.push(format!(
                "- full model best on {metric}: {} (best: {who}, {v:.4e})",
                yes(who == "vqface, full")
            ));
        }
    }
    if let (Some(st), Some(qt)) = (find("vqface, without s,t"), find("vqface, without Q_top"))
        && let (Some(a), Some(b)) = (st.mve, qt.mve)
    {
        lines.push(format!(
            "- removing s,t hurts more than removing Q_top (MVE {a:.4e} vs {b:.4e}): {}",
            yes(a > b)
        ));
    }
    if let (Some(st), Some(mf)) = (find("vqface, without s,t"), find("mean face"))
        && let (Some(a), Some(b), Some(la), Some(lb)) = (st.mve, mf.mve, st.lve, mf.lve)
    {
        lines.push(format!(
            "- without s,t beats the mean face (MVE {a:.4e} vs {b:.4e}, LVE {la:.4e} vs {lb:.4e}): {}",
            yes(a < b && la < lb)
        ));
    }
    if lines.is_empty() {
        "not enough measured variants to check the order".into()
    } else {
        lines.join("\n")
    }
}

/// A fixed-width text table: a title line, a header and rows of cells joined by one space,
/// each cell right-aligned to its column's width, or left-aligned where the width is negative.
struct TextTable {
    out: String,
    widths: Vec<isize>,
}

impl TextTable {
    fn new(title: &str, columns: &[(&str, isize)]) -> Self {
        let mut t = Self {
            out: format!("{title}\n"),
            widths: columns.iter().map(|c| c.1).collect(),
        };
        t.row(columns.iter().map(|c| c.0.to_string()));
        t
    }

    fn row(&mut self, cells: impl IntoIterator<Item = String>) {
        let line: Vec<String> = cells
            .into_iter()
            .zip(&self.widths)
            .map(|(c, &w)| match w.unsigned_abs() {
                n if w < 0 => format!("{c:<n$}"),
                n => format!("{c:>n$}"),
            })
            .collect();
        self.out.push_str(&line.join(" "));
        self.out.push('\n');
    }
}

/// The lip-sync and codebook summary as a text table.
pub fn sync_text(m: &Measured) -> String {
    let mut sync = TextTable::new(
        "\nLip sync (jaw opening vs ground truth, per clip, averaged) and jaw yaw/roll motion",
        &[
            ("part", -8),
            ("source", -24),
            ("clips", 6),
            ("correlation", 11),
            ("r ≥ 0.8", 9),
            ("amplitude", 10),
            ("yaw/roll std", 13),
            ("GT yaw/roll", 10),
        ],
    );
    for s in &m.sync {
        sync.row([
            s.part.clone(),
            s.source.clone(),
            s.clips.to_string(),
            format!("{:.3}", s.jaw_correlation),
            format!("{:.0}%", 100.0 * s.correlated_share),
            format!("{:.3}", s.jaw_amplitude),
            format!("{:.2e}", s.jaw_side_std),
            format!("{:.2e}", s.ground_truth_side_std),
        ]);
    }
    let mut codes = TextTable::new(
        "\nCodebooks (stage 1 on the ground truth; stage 2's nearest codes and τ sampling)",
        &[
            ("part", -8),
            ("level", -7),
            ("codes", 6),
            ("s1 perplex.", 12),
            ("s1 used", 12),
            ("s2 used", 12),
            ("median gap", 11),
            ("τ", 6),
            ("P(nearest)", 14),
        ],
    );
    for c in &m.codes {
        codes.row([
            c.part.clone(),
            c.level.clone(),
            c.codes.to_string(),
            format!("{:.1}", c.stage1_perplexity),
            c.stage1_used.to_string(),
            c.stage2_used.to_string(),
            format!("{:.4}", c.median_gap),
            c.tau.to_string(),
            format!("{:.3}", c.nearest_probability),
        ]);
    }
    sync.out + &codes.out
}

fn variant_label(v: Variant) -> &'static str {
    match v {
        Variant::Full => "full",
        Variant::NoSt => "without s,t",
        Variant::NoQtop => "without Q_top",
        Variant::NoStQtop => "without s,t,Q_top",
    }
}

fn cell(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.4e}")).unwrap_or_else(|| "–".into())
}

fn markdown(title: &str, rows: &[Row]) -> String {
    let mut s = format!(
        "## {title}\n\nSI units: MVE and Diversity in m; LVE, MEE and CE in m²; FDD in m when \
         pooled (the paper's code), in m² when per sequence (CodeTalker/ProbTalk3D): each row \
         names its variant, and measured rows give the per-sequence value too. Measured rows on \
         a SYNTHETIC corpus are not comparable with published 3DMEAD numbers. Speed (this \
         machine): real-time factor of generating 10 s of speech without / with the speech \
         encoder, and training minutes.\n\n\
         | model | MVE | LVE | FDD | FDD variant | FDD (sequence) | MEE | CE | Diversity | speed: RTF / with speech / train min | source |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n"
    );
    for r in rows {
        let note = r
            .note
            .as_deref()
            .map(|n| format!(" — {n}"))
            .unwrap_or_default();
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {}{} |\n",
            r.model,
            cell(r.mve),
            cell(r.lve),
            cell(r.fdd),
            r.fdd_variant,
            cell(r.fdd_sequence),
            cell(r.mee),
            cell(r.ce),
            cell(r.diversity),
            speed_cell(r.speed),
            r.source,
            note
        ));
    }
    s
}

/// `RTF / RTF with speech / training minutes`, `–` where not measured.
fn speed_cell(s: Option<Speed>) -> String {
    match s {
        None => "–".into(),
        Some(s) => format!(
            "{:.4} / {:.4} / {}",
            s.rtf,
            s.rtf_with_speech,
            s.train_minutes
                .map(|m| format!("{m:.1}"))
                .unwrap_or_else(|| "–".into())
        ),
    }
}

/// A table as fixed-width text.
pub fn table_text(title: &str, rows: &[Row]) -> String {
    let mut t = TextTable::new(
        &format!("{title}  (SI: m, m²; FDD: pooled in m or sequence in m², as each row says)"),
        &[
            ("model", -34),
            ("MVE", 11),
            ("LVE", 11),
            ("FDD", 11),
            ("FDD var", 8),
            ("MEE", 11),
            ("CE", 11),
            ("Diversity", 11),
            ("RTF/+speech/train min", 22),
            // Two spaces before the source, as a left-aligned cell after an empty one.
            ("", 0),
            ("source", 0),
        ],
    );
    for r in rows {
        t.row([
            r.model.clone(),
            cell(r.mve),
            cell(r.lve),
            cell(r.fdd),
            r.fdd_variant.clone(),
            cell(r.mee),
            cell(r.ce),
            cell(r.diversity),
            speed_cell(r.speed),
            String::new(),
            r.source.clone(),
        ]);
    }
    t.out
}

fn write_outputs(dir: &Path, stem: &str, title: &str, rows: &[Row]) -> Result<()> {
    crate::assets::write_file(
        &dir.join(format!("{stem}.md")),
        markdown(title, rows).as_bytes(),
    )?;
    crate::assets::write_file(
        &dir.join(format!("{stem}.json")),
        &serde_json::to_vec_pretty(rows)?,
    )?;
    eprintln!(
        "wrote {} and {}",
        dir.join(format!("{stem}.md")).display(),
        dir.join(format!("{stem}.json")).display()
    );
    Ok(())
}

/// Figure 3: per-vertex mean and standard deviation of motion, one panel per source.
fn figure3(dir: &Path, m: &Measured, flame_path: Option<&Path>) -> Result<()> {
    let model = crate::assets::load_flame(flame_path)?;
    let renderer = MeshRenderer::new(&model.faces, model.n_verts)?;
    let cam = Camera {
        width: 320,
        height: 320,
        ..Camera::default()
    }
    .centred_on(&m.template);
    for (k, what) in ["mean", "std"].iter().enumerate() {
        let stats: Vec<Vec<f32>> = m
            .motions
            .iter()
            .map(|(_, mo)| {
                if k == 0 {
                    mo.mean_std().0
                } else {
                    mo.mean_std().1
                }
            })
            .collect();
        // In metres: the colour bar prints its labels in millimetres.
        let max = stats
            .iter()
            .flatten()
            .cloned()
            .fold(0.0f32, f32::max)
            .max(1e-9);
        let mut panels = Vec::new();
        for s in &stats {
            panels.push(renderer.render(&m.template, Some(&colormap::colors(s, max)), &cam)?);
        }
        let labels: Vec<&str> = m.motions.iter().map(|(n, _)| n.as_str()).collect();
        let title = if k == 0 {
            "motion (mm)"
        } else {
            "motion std (mm)"
        };
        let img =
            colormap::with_colorbar_titled(&Image::side_by_side(&panels, &labels), max, title);
        let path = dir.join(format!("fig3_motion_{what}.png"));
        img.save_png(&path)?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

/// What `table1` measured and wrote.
pub struct Table1 {
    /// Published rows, then the measured ones.
    pub rows: Vec<Row>,
    pub measured: Measured,
    /// The controllability report as markdown (absent with `no_control`).
    pub control_markdown: Option<String>,
}

/// Table 1 of `run`: measures it, writes `table1.md/json`, `per_clip.json`, `lip_sync.json`,
/// `controllability.md/json` and Figure 3 into the run directory.
pub fn table1(run: &Path, a: &EvalOptions) -> Result<Table1> {
    a.check()?;
    let m = measure(run, a, true, true)?;
    let mut rows = published_table1();
    rows.extend(m.rows.iter().cloned());
    write_outputs(run, "table1", "Table 1", &rows)?;
    let write = |name: &str, bytes: Vec<u8>| -> Result<()> {
        let path = run.join(name);
        crate::assets::write_file(&path, &bytes)?;
        eprintln!("wrote {}", path.display());
        Ok(())
    };
    write("per_clip.json", serde_json::to_vec_pretty(&m.per_clip)?)?;
    write(
        "lip_sync.json",
        serde_json::to_vec_pretty(&serde_json::json!({"sync": m.sync, "codes": m.codes}))?,
    )?;
    let control_markdown = match &m.control {
        Some(c) => {
            let md = crate::control::markdown(c);
            write("controllability.md", md.clone().into_bytes())?;
            write("controllability.json", serde_json::to_vec_pretty(c)?)?;
            Some(md)
        }
        None => None,
    };
    figure3(run, &m, a.flame.as_deref())?;
    Ok(Table1 {
        rows,
        measured: m,
        control_markdown,
    })
}

/// What `table2` measured and wrote.
pub struct Table2 {
    pub rows: Vec<Row>,
    /// Whether the published order holds, in words.
    pub order: String,
    /// With more stage-2 seeds: the order on the seeds' means, and how often it held.
    pub seeds_order: Option<String>,
}

/// Table 2: the four variants of `run`'s configuration (given in `variant_runs`, or trained
/// beside `run` as `RUN-VARIANT`), measured alike; writes `table2.md/json` into `run`.
///
/// With `stage2_seeds`, each variant's stage 2 is also retrained from each of those seeds on
/// the variant's own stage 1 (into `VARIANT_RUN-s2seedN`, kept for the next call) and measured
/// alike: on this corpus the variants' differences in MVE are of the size one stage-2 seed
/// moves them, so a one-seed table can order them either way (README "Table 2 on the
/// default"). The table then also has each seed's row and the means, and the order is checked
/// on the means and seed by seed.
pub fn table2(
    run: &Path,
    variant_runs: &[PathBuf],
    stage2_seeds: &[u64],
    a: &EvalOptions,
) -> Result<Table2> {
    a.check()?;
    let base = RunConfig::read(&run.join("run.json"))?;
    let mut runs: Vec<(Variant, PathBuf)> = Vec::new();
    for r in variant_runs {
        let c = RunConfig::read(&r.join("run.json"))?;
        runs.push((c.stage1.variant, r.clone()));
    }
    if !runs.iter().any(|(v, _)| *v == base.stage1.variant) {
        runs.push((base.stage1.variant, run.to_path_buf()));
    }
    for v in Variant::ALL {
        if runs.iter().any(|(rv, _)| *rv == v) {
            continue;
        }
        let dir = sibling(run, v.name());
        if !vqvae2::train::RunDir::new(dir.join("stage2"))
            .last_model()
            .exists()
        {
            eprintln!(
                "table 2: training variant {} into {}",
                v.name(),
                dir.display()
            );
            let mut cfg = base.clone();
            cfg.stage1 = cfg.stage1.with_variant(v);
            std::fs::create_dir_all(&dir)?;
            crate::run::mark_derived(&dir, run, &format!("Table 2 variant {}", v.name()))?;
            let cfg_path = dir.join("requested.json");
            crate::assets::write_file(&cfg_path, &serde_json::to_vec_pretty(&cfg)?)?;
            crate::train::train(&crate::train::TrainRequest::from_config(
                &cfg_path, &dir, a.quiet,
            ))?;
        }
        runs.push((v, dir));
    }
    runs.sort_by_key(|(v, _)| Variant::ALL.iter().position(|x| x == v));
    let mut rows = published_table2();
    let mut measured = Vec::new();
    for (v, r) in &runs {
        // The base run also gives the mean face, the reference the order check needs.
        let m = measure(r, a, *v == base.stage1.variant, false)?;
        measured.extend(m.rows.iter().cloned());
        rows.extend(m.rows);
    }
    let seeds_order = if stage2_seeds.is_empty() {
        None
    } else {
        let (seed_rows, text) = over_seeds(&runs, &measured, base.train2.seed, stage2_seeds, a)?;
        rows.extend(seed_rows);
        Some(text)
    };
    let title = "Table 2 (ablations)";
    write_outputs(run, "table2", title, &rows)?;
    let order = table2_order(&measured);
    let md = run.join("table2.md");
    let mut text = std::fs::read_to_string(&md).unwrap_or_default();
    text.push_str(&format!(
        "\n## Does the published order hold here?\n\n{order}\n"
    ));
    if let Some(s) = &seeds_order {
        text.push_str(&format!("\n{s}\n"));
    }
    crate::assets::write_file(&md, text.as_bytes())?;
    Ok(Table2 {
        rows,
        order,
        seeds_order,
    })
}

/// Table 2's variants over more stage-2 seeds (see [`table2`]): each seed's test row
/// (`vqface, VARIANT, stage-2 seed N`) and the means over all seeds including the runs' own
/// (`vqface, VARIANT, mean of K stage-2 seeds`), and the order checks in words.
fn over_seeds(
    runs: &[(Variant, PathBuf)],
    measured: &[Row],
    own_seed: u64,
    seeds: &[u64],
    a: &EvalOptions,
) -> Result<(Vec<Row>, String)> {
    let mut all_seeds = vec![own_seed];
    for s in seeds {
        if !all_seeds.contains(s) {
            all_seeds.push(*s);
        }
    }
    let find = |rows: &[Row], name: &str| rows.iter().find(|r| r.model == name).cloned();
    let mut out = Vec::new();
    // Per variant, its test row under every seed, the runs' own seed first.
    let mut per_variant: Vec<(Variant, Vec<Row>)> = Vec::new();
    for (v, dir) in runs {
        let name = format!("vqface, {}", variant_label(*v));
        let own = find(measured, &name)
            .with_context(|| format!("{}: no test row {name}", dir.display()))?;
        let mut rows = vec![own];
        for &seed in &all_seeds[1..] {
            let seed_dir = stage2_seed_run(dir, seed, a.quiet)?;
            let m = measure(&seed_dir, a, false, false)?;
            let mut row = find(&m.rows, &name)
                .with_context(|| format!("{}: no test row {name}", seed_dir.display()))?;
            row.model = format!("{name}, stage-2 seed {seed}");
            out.push(row.clone());
            rows.push(row);
        }
        per_variant.push((*v, rows));
    }
    let k = all_seeds.len();
    let mut means = Vec::new();
    for (v, rows) in &per_variant {
        let mean = |get: Column| -> Option<f64> {
            let vals: Option<Vec<f64>> = rows.iter().map(get).collect();
            vals.map(|v| v.iter().sum::<f64>() / v.len() as f64)
        };
        let row = Row {
            model: format!("vqface, {}, mean of {k} stage-2 seeds", variant_label(*v)),
            source: format!("{}; mean over stage-2 seeds {all_seeds:?}", rows[0].source),
            mve: mean(|r| r.mve),
            lve: mean(|r| r.lve),
            fdd: mean(|r| r.fdd),
            mee: mean(|r| r.mee),
            ce: mean(|r| r.ce),
            diversity: mean(|r| r.diversity),
            fdd_variant: rows[0].fdd_variant.clone(),
            fdd_sequence: mean(|r| r.fdd_sequence),
            note: None,
            speed: None,
        };
        means.push((*v, row));
    }
    out.extend(means.iter().map(|(_, r)| r.clone()));
    // The order check on the means, under the plain variant names it looks for.
    let mut named: Vec<Row> = means
        .iter()
        .map(|(v, r)| Row {
            model: format!("vqface, {}", variant_label(*v)),
            ..r.clone()
        })
        .collect();
    named.extend(find(measured, "mean face"));
    let mut text = format!(
        "## Over {k} stage-2 seeds {all_seeds:?} (each variant's own stage 1)\n\nOn the means:\n{}\n",
        table2_order(&named)
    );
    // Seed by seed: where the full model is lowest.
    for (metric, get) in ORDER_METRICS {
        let wins = (0..k)
            .filter(|&j| {
                let vals: Vec<(Variant, f64)> = per_variant
                    .iter()
                    .filter_map(|(v, rows)| get(&rows[j]).map(|x| (*v, x)))
                    .collect();
                vals.iter()
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .is_some_and(|(v, _)| *v == Variant::Full)
            })
            .count();
        text.push_str(&format!(
            "- full model lowest on {metric} under {wins} of {k} seeds\n"
        ));
    }
    Ok((out, text))
}

/// The run `dir` with its stage 2 retrained from `seed` on its stage 1: a sibling
/// `DIR-s2seedN` holding a copy of the stage-1 checkpoint, the text cache and `run.json` with
/// `train2.seed` set; trained when its stage 2 is not there yet.
fn stage2_seed_run(dir: &Path, seed: u64, quiet: bool) -> Result<PathBuf> {
    let out = sibling(dir, &format!("s2seed{seed}"));
    if vqvae2::train::RunDir::new(out.join("stage2"))
        .last_model()
        .exists()
    {
        return Ok(out);
    }
    let stage1 = dir.join("stage1");
    let copy = out.join("stage1");
    std::fs::create_dir_all(&copy).with_context(|| format!("creating {}", copy.display()))?;
    for e in std::fs::read_dir(&stage1).with_context(|| format!("reading {}", stage1.display()))? {
        let e = e.with_context(|| format!("reading {}", stage1.display()))?;
        if e.file_type().is_ok_and(|t| t.is_file()) {
            std::fs::copy(e.path(), copy.join(e.file_name()))
                .with_context(|| format!("copying {}", e.path().display()))?;
        }
    }
    let cache = dir.join("text_cache.json");
    if cache.is_file() {
        std::fs::copy(&cache, out.join("text_cache.json"))
            .with_context(|| format!("copying {}", cache.display()))?;
    }
    crate::run::mark_derived(&out, dir, &format!("Table 2 stage-2 seed {seed}"))?;
    let mut cfg = RunConfig::read(&dir.join("run.json"))?;
    cfg.train2.seed = seed;
    crate::assets::write_file(&out.join("run.json"), &serde_json::to_vec_pretty(&cfg)?)?;
    if !quiet {
        eprintln!(
            "table 2: stage 2 of {} from seed {seed} into {}",
            dir.display(),
            out.display()
        );
    }
    // Resumed: stage 1 is there, and stage 2 trains on the run.json just written.
    let request = crate::train::TrainRequest {
        resume: Some(out.clone()),
        stage: "2".into(),
        quiet,
        ..crate::run::flag_defaults()
    };
    crate::train::train(&request)?;
    Ok(out)
}

#[cfg(test)]
mod text_table_tests {
    use super::TextTable;

    #[test]
    fn cells_align_to_their_column_and_a_long_one_pushes_the_row_on() {
        let mut t = TextTable::new("T", &[("name", -6), ("value", 7), ("", 0), ("note", 0)]);
        t.row(["ab".to_string(), "1.5".into(), String::new(), "x".into()]);
        t.row([
            "abcdefgh".to_string(),
            "22".into(),
            String::new(),
            "y".into(),
        ]);
        assert_eq!(
            t.out,
            "T\nname     value  note\nab         1.5  x\nabcdefgh      22  y\n"
        );
    }
}
