//! A Table 1 baseline measured by vqface's protocol on the same clips.

use super::*;
use crate::baselines::{Baseline, Output};

/// What names one trained baseline beside a run: its kind, representation and training seed
/// (`None`: the recipe's own).
pub(super) type Which = (BaselineKind, Space, Option<u64>);

/// A baseline's rows (one per part), lip sync and the loaded model (for the speed column):
/// trained beside the run first if missing, then generated per clip — one generation for a
/// deterministic model (so no MEE, CE or Diversity, as in the paper), the run's number of
/// samples (seeded per clip as vqface's) for a sampling one — decoded and measured exactly as
/// the vqface rows are.
pub(super) fn measure_baseline(
    which: Which,
    cx: &EvalContext<'_>,
) -> Result<(Vec<Row>, Vec<SyncSummary>, Baseline)> {
    let (kind, space, seed) = which;
    train_if_missing(which, cx)?;
    let model = Baseline::load(cx.run, which, cx.data.speech_dim, &cx.device)?;
    let note = Some(note(&model, seed, cx));
    let samples = if model.stochastic() { cx.a.samples } else { 1 };
    let label = crate::baselines::label(kind, space);
    let seeds = seed.map_or(Seeds::Own, Seeds::Training);
    let (mut rows, mut sync) = (Vec::new(), Vec::new());
    // ProbTalk3D's own model predicts ψ[0:50]: it is also scored on those alone.
    let own_terms = (kind == BaselineKind::ProbTalk3D && space == Space::Params53)
        .then_some(baselines::probtalk3d::Params::Reference53.expressions());
    for (part, clips) in &cx.parts {
        let mut e = cx.evaluator()?;
        let mut e_own = (own_terms.map(|n| cx.evaluator().map(|e| (n, e)))).transpose()?;
        let mut acc = SyncAcc::default();
        let bar =
            vqvae2::progress::counter(clips.len(), &format!("{label} on {part} clips"), cx.a.quiet);
        for &c in clips {
            let (gt, verts) = clip_vertices(&model, samples, c, cx, &mut acc)?;
            let refs: Vec<&[f32]> = verts.iter().map(|v| v.as_slice()).collect();
            let name = &cx.data.corpus.clips()[c].name;
            e.add_clip(&gt, &refs).with_context(|| name.clone())?;
            if let Some((n, e_own)) = e_own.as_mut() {
                let gt_own = cx.decode(&first_expressions(&cx.data.faces[c], *n), c)?;
                e_own
                    .add_clip(&gt_own, &refs)
                    .with_context(|| name.clone())?;
            }
            bar.inc(1);
        }
        bar.finish_and_clear();
        if model.output() == Output::Params {
            // Lip sync reads the jaw parameter: a vertex-space model has none.
            sync.push(acc.summary(*part, &label));
        }
        let key = |source| RowKey {
            source,
            part: *part,
            seeds,
        };
        let source = cx.source(*part, clips.len(), samples);
        let row = key(RowSource::Baseline(kind, space));
        rows.push(measured(row, &source, &e.finish()?, note.clone()));
        if let Some((n, e_own)) = e_own {
            let own_note = format!(
                "scored on the {n} expression components it predicts: the ground truth's \
                 ψ[{n}:100] set to 0 (the row above, against all 100, has an error floor from \
                 those it cannot predict); {}",
                note.as_deref().unwrap_or_default()
            );
            let row = key(RowSource::BaselineOwnTerms(kind, space));
            rows.push(measured(row, &source, &e_own.finish()?, Some(own_note)));
        }
    }
    Ok((rows, sync, model))
}

/// Trains `which` beside the run with `--baseline-preset` (and `--baseline-budget`) unless
/// it is trained.
fn train_if_missing((kind, space, seed): Which, cx: &EvalContext<'_>) -> Result<()> {
    let a = cx.a;
    let plan = crate::baselines::Plan {
        preset: a.baseline_preset,
        seed,
        budget_s: a.baseline_budget.map(|b| b.seconds(cx.run)).transpose()?,
    };
    if crate::baselines::is_trained(cx.run, kind, space, &plan)? {
        return Ok(());
    }
    eprintln!(
        "training baseline {}{} beside {} ({} preset)",
        crate::baselines::label(kind, space),
        seed.map(|s| format!(" from seed {s}")).unwrap_or_default(),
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
    let t = crate::baselines::train(kind, space, &plan, &beside, a.quiet)?;
    eprintln!(
        "{kind}: trained in {:.1} min ({})",
        t.seconds / 60.0,
        t.dir.display()
    );
    Ok(())
}

/// Face parameters `(T, 103)` with every expression component from `n` on set to 0.
fn first_expressions(face: &[f32], n: usize) -> Vec<f32> {
    let mut f = face.to_vec();
    for frame in f.chunks_exact_mut(FRAME_DIM) {
        frame[n..flame::EXPR_DIM].fill(0.0);
    }
    f
}

/// The note of a baseline's rows: its section, representation, conditioning, recipe and
/// sampling.
fn note(model: &Baseline, seed: Option<u64>, cx: &EvalContext<'_>) -> String {
    let (kind, space) = (model.kind, model.space);
    let dir = crate::baselines::seeded_dir(cx.run, kind, space, seed);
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
    let sampling = if kind == BaselineKind::CodeTalkerNd {
        format!(
            "CodeTalker's trained model with every face component's code drawn from              softmax(−d²/τ) at inference only (τ = {} per 64 code values, BASELINES.md §2.7              item 7), {} samples per clip",
            crate::baselines::CODETALKER_ND_TAU,
            cx.a.samples
        )
    } else if model.stochastic() {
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
        "baseline trained here: BASELINES.md {}, {representation}, on the run's speech features ({}, one audio key per frame), {conditions}, {} preset{}{}{}; {sampling}; the published row is on 3DMEAD with the reference's speech encoder",
        kind.section(),
        cx.cfg.speech,
        recipe["preset"].as_str().unwrap_or("?"),
        recipe["seed"]
            .as_u64()
            .map(|s| format!(", seed {s}"))
            .unwrap_or_default(),
        recipe["budget_seconds"]
            .as_f64()
            .map(|s| format!(", a time budget of {:.1} min", s / 60.0))
            .unwrap_or_default(),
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

#[cfg(test)]
mod tests {
    use super::first_expressions;

    #[test]
    fn only_the_expressions_from_n_on_are_cleared() {
        let face: Vec<f32> = (0..2 * 103).map(|i| i as f32 + 1.0).collect();
        let f = first_expressions(&face, 50);
        for (t, frame) in f.chunks_exact(103).enumerate() {
            let orig = &face[t * 103..(t + 1) * 103];
            assert_eq!(&frame[..50], &orig[..50]);
            assert!(frame[50..100].iter().all(|&x| x == 0.0));
            assert_eq!(&frame[100..], &orig[100..], "the jaw is kept");
        }
    }
}
