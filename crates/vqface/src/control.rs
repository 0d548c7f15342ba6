//! Controllability, the paper's central claim, measured: does a generation show the emotion
//! (and the subject's motion style) it was asked for?
//!
//! Two classifiers are fitted on the training split's ground truth: emotion (8 classes) from
//! upper-face motion, subject from lip and upper-face motion. Features per clip: for every
//! vertex of the region and each coordinate, the mean and the standard deviation over time of
//! its displacement from the clip's neutral face (its shape, zero expression and jaw), i.e.
//! [`metrics::probe::motion_features`]; classifier: [`metrics::probe::RidgeClassifier`] with
//! ridge 0.1. On the test part (seen subjects, unseen sentences) each clip is generated
//! (one sample, the clip's `eval` seed) with its own sentence, with the sentence of each other
//! emotion (same audio, same subject, same intensity where the emotion has it), and with each
//! other training subject's one-hot (its own sentence).

use crate::error::{Context, Result};
use corpus::{Emotion, FRAME_DIM, TextGenerator};
use metrics::Evaluator;
use metrics::probe::{RidgeClassifier, motion_features};
use serde::Serialize;

use crate::dataset::Prepared;
use crate::run::{self as pipeline, RunConfig};

/// Ridge factor of both classifiers (λ = 0.1 · mean diagonal of the kernel).
pub const RIDGE: f64 = 0.1;

/// One emotion's (or subject's) row: its test clips, the classifier's accuracy on their
/// ground truth and on their own-sentence generations, and the swaps *to* it that the
/// classifier reads as it.
#[derive(Debug, Clone, Serialize)]
pub struct ClassRow {
    /// The emotion's or the subject's name.
    pub class: String,
    pub test_clips: usize,
    pub ground_truth: f64,
    pub own_sentence: f64,
    pub swap_success: f64,
    pub swaps: usize,
}

impl ClassRow {
    /// From counts `[test clips, ground truth hits, own-sentence hits, swaps, swap hits]`.
    fn new(class: String, r: &[usize; 5]) -> Self {
        Self {
            class,
            test_clips: r[0],
            ground_truth: share(r[1], r[0]),
            own_sentence: share(r[2], r[0]),
            swap_success: share(r[4], r[3]),
            swaps: r[3],
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Controllability {
    pub synthetic: bool,
    pub classifier: String,
    pub train_clips: usize,
    pub test_clips: usize,
    pub emotion_ground_truth: f64,
    pub emotion_own_sentence: f64,
    pub emotion_swap_success: f64,
    pub emotion_swaps: usize,
    /// Subject classifier accuracy on the ground truth, on own-sentence generations, and on
    /// emotion-swapped generations (identity preserved under an emotion swap).
    pub subject_ground_truth: f64,
    pub subject_own_sentence: f64,
    pub subject_under_emotion_swap: f64,
    pub subject_swap_success: f64,
    pub subject_swaps: usize,
    /// Emotion read correctly after an identity swap (emotion preserved).
    pub emotion_under_subject_swap: f64,
    /// Pooled LVE (m²) of own-sentence generations, emotion swaps and identity swaps against
    /// the clip's ground truth: what a swap costs the lips.
    pub lve_own: f64,
    pub lve_emotion_swap: f64,
    pub lve_subject_swap: f64,
    pub per_emotion: Vec<ClassRow>,
    pub per_subject: Vec<ClassRow>,
}

/// Parameters `(T, 103)` of clip `c` → its vertices `(T, V, 3)` (with the clip's shape).
pub type Decode<'a> = dyn Fn(&[f32], usize) -> Result<Vec<f32>> + 'a;

/// What the measurement needs from `eval`.
pub struct Inputs<'a> {
    pub cfg: &'a RunConfig,
    pub run: &'a std::path::Path,
    pub generator: &'a vqvae2::Generator,
    pub data: &'a Prepared,
    pub decode: &'a Decode<'a>,
    pub template: &'a [f32],
    pub lips: &'a [usize],
    pub upper: &'a [usize],
    pub seed: u64,
    pub device: &'a burn::tensor::Device,
    pub quiet: bool,
}

fn share(hits: usize, n: usize) -> f64 {
    if n == 0 {
        f64::NAN
    } else {
        hits as f64 / n as f64
    }
}

/// Emotion and identity controllability of the run's generator on the test split: ridge
/// classifiers fitted on the training split's ground truth judge the generated faces under
/// each clip's own sentence, under every other emotion's sentence and under every other
/// training subject's identity.
pub fn measure(inp: &Inputs) -> Result<Controllability> {
    let features = Features::new(inp);
    let classifiers = Classifiers::fit(inp, &features)?;
    let cfg = inp.cfg;
    let (_, enc) =
        crate::encoders::text_encoder(cfg.text, cfg.text_weights.as_deref(), inp.device)?;
    let cache_path = inp.run.join("text_cache.json");
    let mut study = Study {
        inp,
        cache: text::EmbeddingCache::open(&cache_path, enc.as_ref())?,
        enc,
        text_gen: TextGenerator::new(cfg.text_seed, false),
        features,
        classifiers,
    };
    let mut tally = Tally::new(inp)?;
    let test: Vec<usize> = inp.data.split.test.clone();
    let bar = vqvae2::progress::counter(test.len(), "controllability", inp.quiet);
    for &c in &test {
        study.clip(c, &mut tally)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    study.cache.save(&cache_path)?;
    tally.finish(&study)
}

/// What the classifiers see of a clip's vertices: per-vertex motion features of the upper
/// face (emotion) and of the lips and upper face (subject), from the clip's neutral face.
struct Features<'a> {
    decode: &'a Decode<'a>,
    upper: &'a [usize],
    style_region: Vec<usize>,
}

impl<'a> Features<'a> {
    fn new(inp: &Inputs<'a>) -> Self {
        let mut r: Vec<usize> = inp.lips.iter().chain(inp.upper).copied().collect();
        r.sort_unstable();
        r.dedup();
        Self {
            decode: inp.decode,
            upper: inp.upper,
            style_region: r,
        }
    }

    /// `(emotion features, subject features)` of vertices `verts` of clip `c`.
    fn of(&self, verts: &[f32], c: usize) -> Result<(Vec<f64>, Vec<f64>)> {
        let neutral = (self.decode)(&vec![0.0; FRAME_DIM], c)?;
        Ok((
            motion_features(verts, &neutral, self.upper),
            motion_features(verts, &neutral, &self.style_region),
        ))
    }
}

/// The emotion and subject classifiers, fitted on the training split's ground truth.
struct Classifiers {
    emo: RidgeClassifier,
    sub: RidgeClassifier,
    train_clips: usize,
}

impl Classifiers {
    fn fit(inp: &Inputs, features: &Features) -> Result<Self> {
        let (data, subjects) = (inp.data, &inp.cfg.subjects);
        let clips = data.corpus.clips();
        let (mut fe, mut le, mut fs, mut ls) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for &c in &data.split.train {
            let gt = (inp.decode)(&data.faces[c], c)?;
            let (e, s) = features.of(&gt, c)?;
            fe.push(e);
            le.push(clips[c].emotion.index());
            if let Some(k) = subjects.iter().position(|x| *x == clips[c].subject) {
                fs.push(s);
                ls.push(k);
            }
        }
        let emo = RidgeClassifier::fit(&fe, &le, Emotion::ALL.len(), RIDGE)
            .context("fitting the emotion classifier")?;
        let sub = RidgeClassifier::fit(&fs, &ls, subjects.len().max(1), RIDGE)
            .context("fitting the subject classifier")?;
        Ok(Self {
            emo,
            sub,
            train_clips: fe.len(),
        })
    }
}

/// The study's fixed parts: inputs, the text encoder (and its cache) for the swapped
/// sentences, and the classifiers.
struct Study<'a> {
    inp: &'a Inputs<'a>,
    enc: Box<dyn text::TextEncoder>,
    cache: text::EmbeddingCache,
    text_gen: TextGenerator,
    features: Features<'a>,
    classifiers: Classifiers,
}

/// Counts and lip errors over the test clips. Per emotion and per subject: [test clips,
/// ground-truth hits, own-sentence hits, swaps to it, swap hits].
struct Tally {
    per_e: Vec<[usize; 5]>,
    per_s: Vec<[usize; 5]>,
    sub_eswap_hits: usize,
    eswaps: usize,
    emo_sswap_hits: usize,
    sswaps: usize,
    e_own: Evaluator,
    e_eswap: Evaluator,
    e_sswap: Evaluator,
}

impl Tally {
    fn new(inp: &Inputs) -> Result<Self> {
        let new_eval = || {
            Evaluator::new(
                inp.template.to_vec(),
                inp.lips.to_vec(),
                inp.upper.to_vec(),
                inp.seed,
            )
        };
        Ok(Self {
            per_e: vec![[0; 5]; Emotion::ALL.len()],
            per_s: vec![[0; 5]; inp.cfg.subjects.len()],
            sub_eswap_hits: 0,
            eswaps: 0,
            emo_sswap_hits: 0,
            sswaps: 0,
            e_own: new_eval()?,
            e_eswap: new_eval()?,
            e_sswap: new_eval()?,
        })
    }
}

impl Study<'_> {
    /// Test clip `c` (skipped when its subject is not a training subject): the ground truth,
    /// the clip's own sentence, every other emotion's sentence and every other subject.
    fn clip(&mut self, c: usize, n: &mut Tally) -> Result<()> {
        let (inp, data) = (self.inp, self.inp.data);
        let meta = &data.corpus.clips()[c];
        let subjects = &inp.cfg.subjects;
        let Some(k_sub) = subjects.iter().position(|x| *x == meta.subject) else {
            return Ok(());
        };
        let (emo, sub) = (&self.classifiers.emo, &self.classifiers.sub);
        let k_emo = meta.emotion.index();
        let gt = (inp.decode)(&data.faces[c], c)?;
        let (ge, gs) = self.features.of(&gt, c)?;
        n.per_e[k_emo][0] += 1;
        n.per_s[k_sub][0] += 1;
        n.per_e[k_emo][1] += usize::from(emo.predict(&ge) == k_emo);
        n.per_s[k_sub][1] += usize::from(sub.predict(&gs) == k_sub);
        let own_id = pipeline::identity_vector(inp.cfg, Some(&meta.subject));
        let own = self.generate(c, &own_id, &data.text_variants[c][0])?;
        n.e_own.add_clip(&gt, &[&own])?;
        let (oe, os) = self.features.of(&own, c)?;
        n.per_e[k_emo][2] += usize::from(emo.predict(&oe) == k_emo);
        n.per_s[k_sub][2] += usize::from(sub.predict(&os) == k_sub);
        // Emotion swaps: same audio and subject, another emotion's sentence.
        for target in Emotion::ALL {
            if target == meta.emotion {
                continue;
            }
            let level = meta.intensity.clamp(1, *target.levels().end());
            let sentence = (self.text_gen).for_clip(&meta.name, meta.gender, target, level, 0);
            let emb = (self.cache).get(self.enc.as_ref(), &[sentence.as_str()], inp.device)?;
            let v = self.generate(c, &own_id, &emb[0])?;
            n.e_eswap.add_clip(&gt, &[&v])?;
            let (ve, vs) = self.features.of(&v, c)?;
            let (emo, sub) = (&self.classifiers.emo, &self.classifiers.sub);
            n.per_e[target.index()][3] += 1;
            n.per_e[target.index()][4] += usize::from(emo.predict(&ve) == target.index());
            n.sub_eswap_hits += usize::from(sub.predict(&vs) == k_sub);
            n.eswaps += 1;
        }
        // Identity swaps: same audio and sentence, another training subject's one-hot.
        for (k, other) in subjects.iter().enumerate() {
            if k == k_sub {
                continue;
            }
            let id = pipeline::identity_vector(inp.cfg, Some(other));
            let v = self.generate(c, &id, &data.text_variants[c][0])?;
            n.e_sswap.add_clip(&gt, &[&v])?;
            let (ve, vs) = self.features.of(&v, c)?;
            let (emo, sub) = (&self.classifiers.emo, &self.classifiers.sub);
            n.per_s[k][3] += 1;
            n.per_s[k][4] += usize::from(sub.predict(&vs) == k);
            n.emo_sswap_hits += usize::from(emo.predict(&ve) == k_emo);
            n.sswaps += 1;
        }
        Ok(())
    }

    /// One sample of clip `c`'s audio with `identity` and sentence embedding `text`, seeded
    /// per clip as `generate`, as vertices.
    fn generate(&self, c: usize, identity: &[f32], text: &[f32]) -> Result<Vec<f32>> {
        let (inp, data) = (self.inp, self.inp.data);
        let meta = &data.corpus.clips()[c];
        let request = vqvae2::Request {
            speech: &data.speech[c],
            frames: data.frames[c],
            identity,
            text: vqvae2::TextInput::Clip(text),
        };
        let seed = pipeline::clip_seed(inp.seed, &meta.name);
        let s = (inp.generator)
            .generate(&request, 1, seed, inp.device)
            .with_context(|| meta.name.clone())?;
        (inp.decode)(&s[0], c)
    }
}

impl Tally {
    /// The shares and lip errors.
    fn finish(self, study: &Study) -> Result<Controllability> {
        let (inp, n) = (study.inp, self);
        let sum = |rows: &[[usize; 5]], i: usize| rows.iter().map(|r| r[i]).sum::<usize>();
        let n_test = sum(&n.per_e, 0);
        let train_clips = study.classifiers.train_clips;
        Ok(Controllability {
            synthetic: inp.cfg.synthetic,
            classifier: format!(
                "ridge (dual form, λ = {RIDGE} · mean kernel diagonal) on standardised \
                 per-clip mean and std over time of each vertex coordinate's displacement from \
                 the clip's neutral face; emotion: {} upper-face vertices, subject: {} lip + \
                 upper-face vertices; fitted on the {train_clips} training clips' ground truth",
                inp.upper.len(),
                study.features.style_region.len(),
            ),
            train_clips,
            test_clips: n_test,
            emotion_ground_truth: share(sum(&n.per_e, 1), n_test),
            emotion_own_sentence: share(sum(&n.per_e, 2), n_test),
            emotion_swap_success: share(sum(&n.per_e, 4), sum(&n.per_e, 3)),
            emotion_swaps: sum(&n.per_e, 3),
            subject_ground_truth: share(sum(&n.per_s, 1), n_test),
            subject_own_sentence: share(sum(&n.per_s, 2), n_test),
            subject_under_emotion_swap: share(n.sub_eswap_hits, n.eswaps),
            subject_swap_success: share(sum(&n.per_s, 4), sum(&n.per_s, 3)),
            subject_swaps: n.sswaps,
            emotion_under_subject_swap: share(n.emo_sswap_hits, n.sswaps),
            lve_own: n.e_own.finish()?.lve,
            lve_emotion_swap: n.e_eswap.finish()?.lve,
            lve_subject_swap: if n.sswaps > 0 {
                n.e_sswap.finish()?.lve
            } else {
                f64::NAN
            },
            per_emotion: (Emotion::ALL.iter().zip(&n.per_e))
                .map(|(e, r)| ClassRow::new(e.name().into(), r))
                .collect(),
            per_subject: (inp.cfg.subjects.iter().zip(&n.per_s))
                .map(|(s, r)| ClassRow::new(s.clone(), r))
                .collect(),
        })
    }
}

fn pct(x: f64) -> String {
    if x.is_nan() {
        "–".into()
    } else {
        format!("{:.1} %", 100.0 * x)
    }
}

/// `controllability.md`.
pub fn markdown(c: &Controllability) -> String {
    let mut s = format!(
        "# Controllability{}\n\nClassifier: {}.\n\n\
         | | ground truth | own sentence | swap success | under the other swap |\n|---|---|---|---|---|\n\
         | emotion ({} test clips, {} emotion swaps) | {} | {} | {} | {} (after identity swaps) |\n\
         | subject ({} identity swaps) | {} | {} | {} | {} (after emotion swaps) |\n\n\
         LVE (m², pooled) against the clip's ground truth: own sentence {:.4e}, emotion swap \
         {:.4e}, identity swap {:.4e}.\n\n\
         | emotion | test clips | ground truth | own sentence | swaps to it | swap success |\n|---|---|---|---|---|---|\n",
        if c.synthetic {
            " (SYNTHETIC corpus)"
        } else {
            ""
        },
        c.classifier,
        c.test_clips,
        c.emotion_swaps,
        pct(c.emotion_ground_truth),
        pct(c.emotion_own_sentence),
        pct(c.emotion_swap_success),
        pct(c.emotion_under_subject_swap),
        c.subject_swaps,
        pct(c.subject_ground_truth),
        pct(c.subject_own_sentence),
        pct(c.subject_swap_success),
        pct(c.subject_under_emotion_swap),
        c.lve_own,
        c.lve_emotion_swap,
        c.lve_subject_swap,
    );
    let rows = |s: &mut String, rows: &[ClassRow]| {
        for r in rows {
            s.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} |\n",
                r.class,
                r.test_clips,
                pct(r.ground_truth),
                pct(r.own_sentence),
                r.swaps,
                pct(r.swap_success)
            ));
        }
    };
    rows(&mut s, &c.per_emotion);
    s.push_str("\n| subject | test clips | ground truth | own sentence | swaps to it | swap success |\n|---|---|---|---|---|---|\n");
    rows(&mut s, &c.per_subject);
    s
}
