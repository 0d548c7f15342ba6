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
        (Part::Test, data.split.test.clone()),
        (Part::Unseen, data.split.unseen.clone()),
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
                part: *part,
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
        sync.push(sync_model.summary(*part, "vqface sample 0"));
        if with_references {
            sync.push(sync_rec.summary(*part, "stage-1 reconstruction"));
        }
        codes.extend(code_stats.summary(*part, &stage2_used, cfg.stage2.tau));
        let source = part_source(&cfg, a, *part, clips.len(), s);
        let key = |source| RowKey {
            source,
            part: *part,
            seeds: Seeds::Own,
        };
        rows.push(measured(
            key(RowSource::Vqface(cfg.stage1.variant)),
            &source,
            &e_model.finish()?,
            note.clone(),
        ));
        if with_references {
            rows.push(measured(
                key(RowSource::Stage1),
                &source,
                &e_rec.finish()?,
                Some("upper bound of the frozen decoder (sees the ground truth)".into()),
            ));
            rows.push(measured(
                key(RowSource::MeanFace),
                &source,
                &e_mean.finish()?,
                Some("training mean parameters for every frame".into()),
            ));
        }
    }
    if with_references {
        let speeds = measure_speeds(run, a, &cfg, &data, &generator, &device)?;
        let own = RowKey::test(RowSource::Vqface(cfg.stage1.variant));
        if let Some(r) = rows.iter_mut().find(|r| r.key == Some(own)) {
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
pub(super) type Decode<'a> = dyn Fn(&[f32], usize) -> Result<Vec<f32>> + 'a;
