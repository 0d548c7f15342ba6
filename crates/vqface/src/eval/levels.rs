//! What each codebook level carries (`eval --codes`): stage 1's arg-min codes of the ground
//! truth, per level, against the clips' emotion, intensity and subject (the uncertainty
//! coefficient `I(code; label) / H(label)` beside its value on labels shuffled across clips,
//! the plug-in estimate's floor), how long a code lasts, and what is left of the face when one
//! level is replaced by its most frequent training code everywhere (MVE, LVE and the upper
//! face's FDD on the test clips, against the intact reconstruction).

use burn::tensor::{Int, Tensor};
use metrics::info;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use super::*;

/// Shuffles of the clips' labels the floor is the mean of.
pub const SHUFFLES: usize = 20;

/// One level's codes against one label.
#[derive(Debug, Clone, Serialize)]
pub struct Carried {
    pub label: String,
    /// `I(code; label) / H(label)` over every position of every clip.
    pub uncertainty: f64,
    /// The same with the labels shuffled across clips (mean of [`SHUFFLES`]).
    pub shuffled: f64,
}

/// One level's figures.
#[derive(Debug, Clone, Serialize)]
pub struct Level {
    pub level: String,
    /// Frames per code position (16 or 8) and positions measured.
    pub frames_per_code: usize,
    pub positions: usize,
    pub carried: Vec<Carried>,
    /// Mean run of one code, in frames.
    pub mean_run_frames: f64,
    /// The most frequent training code, the one the ablation puts everywhere.
    pub most_frequent: usize,
    /// Test clips decoded with this level replaced by `most_frequent` everywhere.
    pub without: Report,
}

/// What [`levels`] measured.
#[derive(Debug, Clone, Serialize)]
pub struct Levels {
    pub clips: usize,
    pub test_clips: usize,
    /// The intact reconstruction of the test clips.
    pub intact: Report,
    pub levels: Vec<Level>,
}

/// Clip `c` whole as a stage-1 batch, and stage 1's pass over it.
fn stage1_pass(cx: &EvalContext<'_>, c: usize) -> (vqvae2::Batch, vqvae2::Stage1Output) {
    let len = cx.data.frames[c];
    let span = Span {
        clip: c,
        start: 0,
        len,
    };
    let b = cx.data.stage1_batch(&[span], &cx.device);
    let out = cx.generator.stage1.forward(&b);
    (b, out)
}

/// A clip's arg-min codes per level (`[top, bottom]`, top empty without it) over its frames.
fn clip_codes(cx: &EvalContext<'_>, c: usize) -> [Vec<usize>; 2] {
    let t = cx.data.frames[c];
    let (_, out) = stage1_pass(cx, c);
    [
        (out.top_codes.map(|x| super::codes::code_list(x, t, 16))).unwrap_or_default(),
        super::codes::code_list(out.bottom_codes, t, 8),
    ]
}

/// Per-position labels of the clips: each position gets its clip's emotion, intensity and
/// subject, as indices.
fn labels(cx: &EvalContext<'_>, clips: &[usize]) -> [Vec<usize>; 3] {
    let metas: Vec<&corpus::ClipMeta> = clips.iter().map(|&c| &cx.data.corpus.clips()[c]).collect();
    let index = |keys: Vec<String>| -> Vec<usize> {
        let mut sorted = keys.clone();
        sorted.sort();
        sorted.dedup();
        keys.iter()
            .map(|k| sorted.binary_search(k).unwrap_or(0))
            .collect()
    };
    [
        index(metas.iter().map(|m| m.emotion.to_string()).collect()),
        index(metas.iter().map(|m| m.intensity.to_string()).collect()),
        index(metas.iter().map(|m| m.subject.clone()).collect()),
    ]
}

/// `U(label | code)` on the positions, and its mean on clip labels shuffled [`SHUFFLES`] times.
fn carried(name: &str, codes: &[Vec<usize>], clip_labels: &[usize], seed: u64) -> Carried {
    let flat = |labels: &[usize]| -> (Vec<usize>, Vec<usize>) {
        let mut c = Vec::new();
        let mut l = Vec::new();
        for (k, &y) in codes.iter().zip(labels) {
            c.extend_from_slice(k);
            l.extend(std::iter::repeat_n(y, k.len()));
        }
        (c, l)
    };
    let (c, l) = flat(clip_labels);
    let uncertainty = info::uncertainty_coefficient(&c, &l).unwrap_or(0.0);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut shuffled = 0.0;
    for _ in 0..SHUFFLES {
        let mut y = clip_labels.to_vec();
        y.shuffle(&mut rng);
        let (c, l) = flat(&y);
        shuffled += info::uncertainty_coefficient(&c, &l).unwrap_or(0.0);
    }
    Carried {
        label: name.into(),
        uncertainty,
        shuffled: shuffled / SHUFFLES as f64,
    }
}

/// The most frequent value (the smallest on ties).
fn most_frequent(codes: &[Vec<usize>]) -> usize {
    let mut counts = std::collections::BTreeMap::new();
    for &k in codes.iter().flatten() {
        *counts.entry(k).or_insert(0usize) += 1;
    }
    (counts.iter())
        .max_by_key(|&(&k, &n)| (n, std::cmp::Reverse(k)))
        .map_or(0, |(&k, _)| k)
}

/// The study on the run's training and test clips.
pub(super) fn levels(cx: &EvalContext<'_>) -> Result<Levels> {
    let (train, test) = (&cx.data.split.train, &cx.data.split.test);
    let clips: Vec<usize> = train.iter().chain(test).copied().collect();
    let codes: Vec<[Vec<usize>; 2]> = clips.iter().map(|&c| clip_codes(cx, c)).collect();
    let labels = labels(cx, &clips);
    let names = [("top", 16), ("bottom", 8)];
    let consts: Vec<usize> = (0..2)
        .map(|l| {
            most_frequent(
                &codes[..train.len()]
                    .iter()
                    .map(|c| c[l].clone())
                    .collect::<Vec<_>>(),
            )
        })
        .collect();
    let [intact, no_top, no_bottom] = ablations(cx, test, &consts)?;
    let mut out = Vec::new();
    for (l, (name, per)) in names.into_iter().enumerate() {
        let level: Vec<Vec<usize>> = codes.iter().map(|c| c[l].clone()).collect();
        if level.iter().all(Vec::is_empty) {
            continue;
        }
        let carried = ["emotion", "intensity", "subject"]
            .iter()
            .zip(&labels)
            .map(|(n, y)| carried(n, &level, y, cx.a.seed ^ l as u64))
            .collect();
        let runs: Vec<f64> = level.iter().map(|k| info::mean_run_length(k)).collect();
        out.push(Level {
            level: name.into(),
            frames_per_code: per,
            positions: level.iter().map(Vec::len).sum(),
            carried,
            mean_run_frames: per as f64 * mean(&runs),
            most_frequent: consts[l],
            without: if l == 0 {
                no_top.clone()
            } else {
                no_bottom.clone()
            },
        });
    }
    Ok(Levels {
        clips: clips.len(),
        test_clips: test.len(),
        intact,
        levels: out,
    })
}

/// The test clips' metrics: the intact reconstruction, with the top level's codes all
/// `consts[0]`, and with the bottom's all `consts[1]`.
fn ablations(cx: &EvalContext<'_>, test: &[usize], consts: &[usize]) -> Result<[Report; 3]> {
    let mut evals = [cx.evaluator()?, cx.evaluator()?, cx.evaluator()?];
    let stage1 = &cx.generator.stage1;
    for &c in test {
        let t = cx.data.frames[c];
        let (b, out) = stage1_pass(cx, c);
        let fill = |x: &Tensor<2, Int>, k: usize| x.zeros_like().add_scalar(k as i64);
        let top = out.top_codes.clone();
        let decoded = [
            out.recon,
            stage1.decode_codes(
                &b,
                top.as_ref().map(|x| fill(x, consts[0])),
                out.bottom_codes.clone(),
            ),
            stage1.decode_codes(&b, top, fill(&out.bottom_codes, consts[1])),
        ];
        let gt = cx.decode(&cx.data.faces[c], c)?;
        for (e, y) in evals.iter_mut().zip(decoded) {
            let p = vqvae2::host(y);
            e.add_clip(&gt, &[&cx.decode(&p[..t * FRAME_DIM], c)?])?;
        }
    }
    let [a, b, c] = evals;
    Ok([a.finish()?, b.finish()?, c.finish()?])
}

/// The study as a short markdown table.
pub fn levels_text(s: &Levels) -> String {
    let mut out = format!(
        "What each level carries (stage 1's codes of the ground truth, {} clips; SYNTHETIC): \
         I(code; label) / H(label), beside the same on labels shuffled across clips; and the \
         {} test clips decoded with the level replaced by its most frequent training code\n\n\
         | level | emotion | intensity | subject | mean run (frames) | MVE without it | LVE \
         without it | FDD without it |\n|---|---|---|---|---|---|---|---|\n",
        s.clips, s.test_clips
    );
    for l in &s.levels {
        let u = |k: usize| {
            let c = &l.carried[k];
            format!("{:.3} ({:.3} shuffled)", c.uncertainty, c.shuffled)
        };
        out += &format!(
            "| {} (1 code / {} frames) | {} | {} | {} | {:.1} | {:.4e} | {:.4e} | {:.4e} |\n",
            l.level,
            l.frames_per_code,
            u(0),
            u(1),
            u(2),
            l.mean_run_frames,
            l.without.mve,
            l.without.lve,
            l.without.fdd_pooled
        );
    }
    out += &format!(
        "\nIntact reconstruction: MVE {:.4e}, LVE {:.4e}, FDD {:.4e}\n",
        s.intact.mve, s.intact.lve, s.intact.fdd_pooled
    );
    out
}
