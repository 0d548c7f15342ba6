//! The per-clip measurement of a run on its held-out parts: the generator, the stage-1
//! reconstruction and the mean face on the same clips, decoded and measured alike.

use super::*;

pub struct Measured {
    /// The measured rows of the table (each part: the model, its stage-1 reconstruction, the
    /// mean face).
    pub rows: Vec<Row>,
    pub(super) motions: Vec<(String, Motion)>,
    pub(super) template: Vec<f32>,
    pub per_clip: Vec<ClipResult>,
    pub sync: Vec<SyncSummary>,
    pub codes: Vec<CodeSummary>,
    pub control: Option<crate::control::Controllability>,
    /// Table 1's silence study (60 s of silence and of noise).
    pub silence: Option<Silence>,
}

/// Index of the jaw opening (pitch) in a face frame, and of its yaw and roll.
pub(super) const JAW_OPEN: usize = corpus::FRAME_DIM - 3;

/// Lip sync over one part of the test split, for one source (model sample 0 or the stage-1
/// reconstruction): per-clip Pearson correlation of the jaw opening with the ground truth's
/// over time, and the ratio of their standard deviations, averaged over clips; and the mean
/// over clips of the std over time of jaw yaw and roll (motion the ground truth may not have).
#[derive(Debug, Clone, Serialize)]
pub struct SyncSummary {
    pub part: Part,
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
    pub part: Part,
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
pub(super) struct SyncAcc {
    pub(super) corr: Vec<f64>,
    pub(super) amp: Vec<f64>,
    pub(super) side: Vec<f64>,
    pub(super) gt_side: Vec<f64>,
}

impl SyncAcc {
    pub(super) fn add(&mut self, generated: &[f32], truth: &[f32]) -> metrics::sync::Sync {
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
    pub(super) fn summary(&self, part: Part, source: &str) -> SyncSummary {
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        SyncSummary {
            part,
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
    pub part: Part,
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
pub(super) fn part_source(
    cfg: &RunConfig,
    a: &EvalOptions,
    part: Part,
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

pub(super) fn part_label(split: SplitKind, part: Part) -> &'static str {
    match (split, part) {
        (SplitKind::Sentence, Part::Unseen) => "unseen sentences, unseen voice",
        (SplitKind::Sentence, _) => "unseen sentences",
        (SplitKind::Benchmark, _) => "unseen MEAD sentence numbers",
        (SplitKind::Reference, _) => "held-out clips; their sentences also occur in training",
    }
}

/// Measures a run on its held-out clips (the test part, and the unseen-voice part where the
/// split has one): the model through the one [`vqvae2::Generator`], and the stage-1
/// reconstruction and the mean face on the same clips.
pub(super) fn measure(
    run: &Path,
    a: &EvalOptions,
    with_references: bool,
    control: bool,
) -> Result<Measured> {
    let cx = EvalContext::load(run, a)?;
    let v = cx.n_verts;
    let mut motions = vec![
        ("ground truth".to_string(), Motion::new(v)),
        (
            format!("vqface {}", cx.cfg.stage1.variant.name()),
            Motion::new(v),
        ),
    ];
    if with_references {
        motions.push(("stage-1 reconstruction".into(), Motion::new(v)));
        motions.push(("mean face".into(), Motion::new(v)));
    }
    if a.save_samples {
        let dir = run.join("eval_samples");
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut out = Collected::default();
    for (pi, (part, clips)) in cx.parts.iter().enumerate() {
        // Figure 3 shows the first part.
        let figure = if pi == 0 { Some(&mut motions) } else { None };
        let mut p = PartRun::new(&cx, *part, with_references, figure)?;
        let bar =
            vqvae2::progress::counter(clips.len(), &format!("evaluating {part} clips"), a.quiet);
        for &c in clips {
            out.per_clip.push(p.clip(c)?);
            bar.inc(1);
        }
        bar.finish_and_clear();
        p.finish(clips.len(), &mut out)?;
    }
    if with_references {
        speeds_and_baselines(&cx, &mut out)?;
    }
    let with_silence = control;
    let control = if control && !a.no_control && !cx.data.split.test.is_empty() {
        let decode = |p: &[f32], c: usize| cx.decode(p, c);
        Some(crate::control::measure(&crate::control::Inputs {
            cfg: &cx.cfg,
            run,
            generator: &cx.generator,
            data: &cx.data,
            decode: &decode,
            template: &cx.template,
            lips: &cx.lips,
            upper: &cx.upper,
            seed: a.seed,
            device: &cx.device,
            quiet: a.quiet,
        })?)
    } else {
        None
    };
    let silence = with_silence.then(|| silence(&cx)).transpose()?;
    Ok(Measured {
        rows: out.rows,
        motions,
        template: cx.template,
        per_clip: out.per_clip,
        sync: out.sync,
        codes: out.codes,
        control,
        silence,
    })
}

/// What the parts' measurements collect.
#[derive(Default)]
pub(super) struct Collected {
    pub(super) rows: Vec<Row>,
    pub(super) per_clip: Vec<ClipResult>,
    pub(super) sync: Vec<SyncSummary>,
    pub(super) codes: Vec<CodeSummary>,
}

/// The speed column of vqface's test row, and every baseline asked for: measured beside the
/// run's rows, with its own speed.
fn speeds_and_baselines(cx: &EvalContext<'_>, out: &mut Collected) -> Result<()> {
    let a = cx.a;
    let speeds = measure_speeds(cx)?;
    let own = RowKey::test(RowSource::Vqface(cx.cfg.stage1.variant));
    if let Some(r) = out.rows.iter_mut().find(|r| r.key == Some(own)) {
        r.speed = Some(speeds.vqface);
    }
    if !a.baselines {
        return Ok(());
    }
    let kinds: Vec<BaselineKind> = match a.baseline_models.is_empty() {
        true => BaselineKind::TABLE1.to_vec(),
        false => (BaselineKind::ALL.into_iter())
            .filter(|k| a.baseline_models.contains(k))
            .collect(),
    };
    for kind in kinds {
        for space in crate::baselines::spaces(kind, a.baseline_space) {
            let (rows, sync, model) = measure_baseline((kind, space, None), cx)?;
            let first = out.rows.len();
            out.rows.extend(rows);
            out.sync.extend(sync);
            // More training seeds (`--seeds`): their rows; lip sync and speed of the own one.
            let seeds = super::seeds::seeds_from(super::seeds::baseline_own_seed(), a.seeds);
            for &s in &seeds[1..] {
                out.rows
                    .extend(measure_baseline((kind, space, Some(s)), cx)?.0);
            }
            let minutes =
                crate::baselines::read_timing(&crate::baselines::dir(cx.run, kind, space))
                    .map(|s| s / 60.0);
            let cond = crate::baselines::condition(
                kind,
                pipeline::identity_vector(&cx.cfg, Some(&speeds.subject)),
                Some(speeds.emotion),
            );
            // One animation, as vqface's speed is timed (a sampling model's samples are
            // separate animations).
            out.rows[first].speed = Some(speed_of(&speeds, minutes, || {
                Ok(model
                    .generate(&speeds.features, speeds.frames, &cond, 1, a.seed)?
                    .concat())
            })?);
        }
    }
    Ok(())
}

/// One part's measurement: the model's samples, and with the references its stage-1
/// reconstruction and the mean face, accumulated clip by clip.
struct PartRun<'c, 'a> {
    cx: &'c EvalContext<'a>,
    part: Part,
    with_references: bool,
    /// Figure 3's motion accumulators, for the part it shows.
    figure: Option<&'c mut Vec<(String, Motion)>>,
    model: Evaluator,
    rec: Evaluator,
    mean: Evaluator,
    sync_model: SyncAcc,
    sync_rec: SyncAcc,
    codes: CodeStats,
    stage2_used: [Vec<usize>; 2],
}

impl<'c, 'a> PartRun<'c, 'a> {
    fn new(
        cx: &'c EvalContext<'a>,
        part: Part,
        with_references: bool,
        figure: Option<&'c mut Vec<(String, Motion)>>,
    ) -> Result<Self> {
        Ok(Self {
            part,
            with_references,
            figure,
            model: cx.evaluator()?,
            rec: cx.evaluator()?,
            mean: cx.evaluator()?,
            sync_model: SyncAcc::default(),
            sync_rec: SyncAcc::default(),
            codes: CodeStats::new(&cx.generator),
            stage2_used: [Vec::new(), Vec::new()],
            cx,
        })
    }

    /// Clip `c`: the model's samples (seeded per clip, as `generate`), measured against its
    /// ground truth, and the references on the same clip.
    fn clip(&mut self, c: usize) -> Result<ClipResult> {
        let (cx, a) = (self.cx, self.cx.a);
        let (data, s) = (&cx.data, a.samples);
        let meta = &data.corpus.clips()[c];
        let t = data.frames[c];
        let gt = cx.decode(&data.faces[c], c)?;
        let seed = pipeline::clip_seed(a.seed, &meta.name);
        let ids = pipeline::identity_vector(&cx.cfg, Some(&meta.subject));
        let request = vqvae2::Request {
            speech: &data.speech[c],
            frames: t,
            identity: &ids,
            text: vqvae2::TextInput::Clip(&data.text_variants[c][0]),
        };
        let samples = (cx.generator)
            .generate(&request, s, seed, &cx.device)
            .with_context(|| meta.name.clone())?;
        if a.save_samples {
            let path = cx
                .run
                .join("eval_samples")
                .join(format!("{}.npy", meta.name));
            crate::service::write_params(&path, &samples, t)?;
        }
        let verts = (samples.iter())
            .map(|p| cx.decode(p, c))
            .collect::<Result<Vec<_>>>()?;
        let refs: Vec<&[f32]> = verts.iter().map(Vec::as_slice).collect();
        let m = (self.model.add_clip(&gt, &refs)).with_context(|| meta.name.clone())?;
        let jaw = self.sync_model.add(&samples[0], &data.faces[c]);
        (self.codes).add(&cx.generator, &request, &cx.device, &mut self.stage2_used);
        // Motion (Figure 3) is measured from the clip's own neutral face (its shape, zero
        // expression and jaw): the figure shows what moves, not how subjects' shapes differ.
        let neutral = match self.figure {
            Some(_) => cx.decode(&vec![0.0; FRAME_DIM], c)?,
            None => Vec::new(),
        };
        if let Some(m) = self.figure.as_deref_mut() {
            m[0].1.add(&gt, &neutral);
            m[1].1.add(&verts[0], &neutral);
        }
        if self.with_references {
            self.references(c, &gt, &neutral)?;
        }
        Ok(ClipResult {
            clip: meta.name.clone(),
            part: self.part,
            subject: meta.subject.clone(),
            emotion: meta.emotion.to_string(),
            level: meta.intensity,
            sentence: meta.transcript.clone().unwrap_or_default(),
            text: data.sentences[c].clone(),
            seed,
            metrics: m,
            jaw_correlation: jaw.correlation,
            jaw_amplitude: jaw.amplitude,
        })
    }

    /// The stage-1 reconstruction and the mean face of clip `c`, measured alike.
    fn references(&mut self, c: usize, gt: &[f32], neutral: &[f32]) -> Result<()> {
        let (cx, data) = (self.cx, &self.cx.data);
        let t = data.frames[c];
        let span = [Span {
            clip: c,
            start: 0,
            len: t,
        }];
        let b1 = data.stage1_batch(&span, &cx.device);
        let out1 = cx.generator.stage1.forward(&b1);
        self.codes.add_stage1(&out1, t);
        let rec = vqvae2::host(out1.recon);
        self.sync_rec.add(&rec[..t * FRAME_DIM], &data.faces[c]);
        let rec_v = cx.decode(&rec[..t * FRAME_DIM], c)?;
        self.rec.add_clip(gt, &[&rec_v])?;
        let mf: Vec<f32> = (cx.mean_face.iter().copied().cycle())
            .take(t * FRAME_DIM)
            .collect();
        let mf_v = cx.decode(&mf, c)?;
        self.mean.add_clip(gt, &[&mf_v])?;
        if let Some(m) = self.figure.as_deref_mut() {
            m[2].1.add(&rec_v, neutral);
            m[3].1.add(&mf_v, neutral);
        }
        Ok(())
    }

    /// The part's rows, lip sync and code use.
    fn finish(self, clips: usize, out: &mut Collected) -> Result<()> {
        let (cx, part) = (self.cx, self.part);
        out.sync
            .push(self.sync_model.summary(part, "vqface sample 0"));
        if self.with_references {
            out.sync
                .push(self.sync_rec.summary(part, "stage-1 reconstruction"));
        }
        (out.codes).extend(
            self.codes
                .summary(part, &self.stage2_used, cx.cfg.stage2.tau),
        );
        let source = cx.source(part, clips, cx.a.samples);
        let key = |source| RowKey {
            source,
            part,
            seeds: Seeds::Own,
        };
        let (window, overlap) = cx.generator.window();
        let note = format!(
            "run {}; text {}, speech {}, preset {}, window {window}/{overlap}",
            cx.run.display(),
            cx.cfg.text,
            cx.cfg.speech,
            cx.cfg.preset,
        );
        let vqface = key(RowSource::Vqface(cx.cfg.stage1.variant));
        (out.rows).push(measured(vqface, &source, &self.model.finish()?, Some(note)));
        if self.with_references {
            out.rows.push(measured(
                key(RowSource::Stage1),
                &source,
                &self.rec.finish()?,
                Some("upper bound of the frozen decoder (sees the ground truth)".into()),
            ));
            out.rows.push(measured(
                key(RowSource::MeanFace),
                &source,
                &self.mean.finish()?,
                Some("training mean parameters for every frame".into()),
            ));
        }
        Ok(())
    }
}
