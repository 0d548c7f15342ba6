//! A Table 1 baseline measured by vqface's protocol on the same clips.

use super::*;

/// A baseline's rows (one per part), lip sync and the loaded model (for the speed column):
/// trained beside the run first if missing, then generated per clip — one generation for a
/// deterministic model (so no MEE, CE or Diversity, as in the paper), the run's number of
/// samples (seeded per clip as vqface's) for a sampling one — decoded and measured exactly as
/// the vqface rows are.
#[allow(clippy::too_many_arguments)]
pub(super) fn measure_baseline(
    name: crate::baselines::BaselineKind,
    space: crate::baselines::Space,
    run: &Path,
    a: &EvalOptions,
    cfg: &RunConfig,
    data: &Prepared,
    parts: &[(Part, Vec<usize>)],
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
            sync.push(acc.summary(*part, &label));
        }
        rows.push(measured(
            RowKey {
                source: RowSource::Baseline(name, space),
                part: *part,
                seeds: Seeds::Own,
            },
            &part_source(cfg, a, *part, clips.len(), samples),
            &e.finish()?,
            note.clone(),
        ));
    }
    Ok((rows, sync, model))
}
