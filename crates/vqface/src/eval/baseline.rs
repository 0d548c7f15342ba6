//! A Table 1 baseline measured by vqface's protocol on the same clips.

use super::*;
use crate::baselines::{Baseline, Output};

/// A baseline's rows (one per part), lip sync and the loaded model (for the speed column):
/// trained beside the run first if missing, then generated per clip — one generation for a
/// deterministic model (so no MEE, CE or Diversity, as in the paper), the run's number of
/// samples (seeded per clip as vqface's) for a sampling one — decoded and measured exactly as
/// the vqface rows are.
pub(super) fn measure_baseline(
    kind: BaselineKind,
    space: Space,
    cx: &EvalContext<'_>,
) -> Result<(Vec<Row>, Vec<SyncSummary>, Baseline)> {
    train_if_missing(kind, space, cx)?;
    let model = Baseline::load(cx.run, kind, space, cx.data.speech_dim, &cx.device)?;
    let note = Some(note(&model, cx));
    let samples = if model.stochastic() { cx.a.samples } else { 1 };
    let label = crate::baselines::label(kind, space);
    let (mut rows, mut sync) = (Vec::new(), Vec::new());
    for (part, clips) in &cx.parts {
        let mut e = cx.evaluator()?;
        let mut acc = SyncAcc::default();
        let bar =
            vqvae2::progress::counter(clips.len(), &format!("{label} on {part} clips"), cx.a.quiet);
        for &c in clips {
            let (gt, verts) = clip_vertices(&model, samples, c, cx, &mut acc)?;
            let refs: Vec<&[f32]> = verts.iter().map(|v| v.as_slice()).collect();
            let name = &cx.data.corpus.clips()[c].name;
            e.add_clip(&gt, &refs).with_context(|| name.clone())?;
            bar.inc(1);
        }
        bar.finish_and_clear();
        if model.output() == Output::Params {
            // Lip sync reads the jaw parameter: a vertex-space model has none.
            sync.push(acc.summary(*part, &label));
        }
        rows.push(measured(
            RowKey {
                source: RowSource::Baseline(kind, space),
                part: *part,
                seeds: Seeds::Own,
            },
            &cx.source(*part, clips.len(), samples),
            &e.finish()?,
            note.clone(),
        ));
    }
    Ok((rows, sync, model))
}

/// Trains `kind` in `space` beside the run with `--baseline-preset` unless it is trained.
fn train_if_missing(kind: BaselineKind, space: Space, cx: &EvalContext<'_>) -> Result<()> {
    let a = cx.a;
    if crate::baselines::is_trained(cx.run, kind, space, a.baseline_preset)? {
        return Ok(());
    }
    eprintln!(
        "training baseline {} beside {} ({} preset)",
        crate::baselines::label(kind, space),
        cx.run.display(),
        a.baseline_preset
    );
    let beside = crate::baselines::Beside {
        run: cx.run,
        data: &cx.data,
        cfg: &cx.cfg,
        layer: &cx.layer,
        device: &cx.device,
    };
    let t = crate::baselines::train(kind, space, a.baseline_preset, &beside, a.quiet)?;
    eprintln!(
        "{kind}: trained in {:.1} min ({})",
        t.seconds / 60.0,
        t.dir.display()
    );
    Ok(())
}

/// The note of a baseline's rows: its section, representation, conditioning, recipe and
/// sampling.
fn note(model: &Baseline, cx: &EvalContext<'_>) -> String {
    let (kind, space) = (model.kind, model.space);
    let dir = crate::baselines::dir(cx.run, kind, space);
    let minutes = crate::baselines::read_timing(&dir).map(|s| s / 60.0);
    let recipe: serde_json::Value = std::fs::read(dir.join("timing.json"))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .unwrap_or_default();
    let representation = match space {
        Space::Vertices => {
            "vertex space (§0.7 rule 1: offsets from the clip's neutral face through this FLAME model)"
        }
        Space::Params => "parameter-space port (§0.7 rule 2: 103 FLAME parameters)",
        Space::Params53 => "its reference representation (§4.1: ψ[0:50] ‖ θ_jaw, min–max scaled)",
    };
    let sampling = if model.stochastic() {
        format!("{} samples per clip", cx.a.samples)
    } else {
        "deterministic: 1 generation per clip".to_string()
    };
    let conditions = if kind.takes_emotion() {
        "style = identity, emotion and intensity labels"
    } else {
        "identity one-hot, no emotion input"
    };
    format!(
        "baseline trained here: BASELINES.md {}, {representation}, on the run's speech features ({}, one audio key per frame), {conditions}, {} preset{}; {sampling}; the published row is on 3DMEAD with the reference's speech encoder",
        kind.section(),
        cx.cfg.speech,
        recipe["preset"].as_str().unwrap_or("?"),
        minutes.map(|m| format!(", {m:.1} min")).unwrap_or_default(),
    )
}

/// Clip `c`'s ground-truth vertices and the baseline's `samples` generations as vertices
/// (seeded per clip as vqface's), written to `eval_samples/` with `--save-samples`; the lip
/// sync of sample 0 goes into `acc`.
fn clip_vertices(
    model: &Baseline,
    samples: usize,
    c: usize,
    cx: &EvalContext<'_>,
    acc: &mut SyncAcc,
) -> Result<(Vec<f32>, Vec<Vec<f32>>)> {
    let (data, a) = (&cx.data, cx.a);
    let meta = &data.corpus.clips()[c];
    let cond = crate::baselines::condition(
        model.kind,
        pipeline::identity_vector(&cx.cfg, Some(&meta.subject)),
        Some((meta.emotion, meta.intensity)),
    );
    let seed = pipeline::clip_seed(a.seed, &meta.name);
    let t = data.frames[c];
    let gens = model
        .generate(&data.speech[c], t, &cond, samples, seed)
        .with_context(|| meta.name.clone())?;
    if a.save_samples {
        // What `generate --baseline` writes for this clip (params.npy, for a port).
        let d =
            (cx.run.join("eval_samples")).join(format!("{}-{}", model.kind, model.space.name()));
        std::fs::create_dir_all(&d).with_context(|| format!("creating {}", d.display()))?;
        crate::service::write_params(&d.join(format!("{}.npy", meta.name)), &gens, t)?;
    }
    let gt = cx.decode(&data.faces[c], c)?;
    let mut verts = Vec::with_capacity(gens.len());
    for (i, p) in gens.iter().enumerate() {
        verts.push(match model.output() {
            Output::Params => {
                if i == 0 {
                    // Lip sync of sample 0, as vqface's rows.
                    acc.add(p, &data.faces[c]);
                }
                cx.decode(p, c)?
            }
            Output::Offsets => {
                let neutral = cx.decode(&vec![0.0; FRAME_DIM], c)?;
                p.chunks_exact(neutral.len())
                    .flat_map(|f| f.iter().zip(&neutral).map(|(m, n)| m + n))
                    .collect()
            }
        });
    }
    Ok((gt, verts))
}
