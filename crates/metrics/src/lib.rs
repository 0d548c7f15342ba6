//! Speech-driven 3D talking-face metrics, exactly as published (SPEC.md §6).
//!
//! Inputs are vertex sequences `(T, V, 3)` in metres, row-major `f32`, a template `(V, 3)`
//! and vertex index sets for the lips and the upper face; nothing here knows about models.
//! An [`Evaluator`] accumulates clip by clip, so a test set never has to be in memory at once.
//!
//! | metric | definition | unit | pooled over |
//! |---|---|---|---|
//! | MVE | mean ‖x − x̂‖₂ over vertices | m | all frames |
//! | LVE | max over lip vertices of ‖x − x̂‖₂² | m² | all frames |
//! | FDD, sequence | per clip: mean over upper-face vertices of std over time of ‖x − template‖²; GT − prediction, signed (CodeTalker, ProbTalk3D) | m² | clips |
//! | FDD, pooled | std over all test frames of (x − template) per upper-face vertex and coordinate; mean of abs(std_gt − std_pred) (the paper's code) | m | all frames |
//! | MEE | LVE of the mean of the samples | m² | all frames |
//! | CE | min over samples of the clip's LVE | m² | clips |
//! | Diversity | mean ‖a_j − b_j‖₂ between two random halves of the samples | m | clips |
//!
//! MVE, LVE and both FDDs use the first sample; MEE, CE and Diversity need two or more.

// Index loops read more clearly than iterator chains in the numeric kernels here.
#![allow(clippy::needless_range_loop)]

pub mod info;
pub mod loudness;
pub mod probe;
pub mod sync;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    #[error("{what}: {reason}")]
    Input { what: String, reason: String },
}

fn input(what: &str, reason: String) -> MetricsError {
    MetricsError::Input {
        what: what.to_string(),
        reason,
    }
}

/// The two published FDD variants.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum FddVariant {
    /// CodeTalker / ProbTalk3D: per sequence, signed GT − prediction, in m².
    Sequence,
    /// The paper's code: pooled over all test frames, absolute per coordinate, in m.
    Pooled,
}

impl FddVariant {
    pub fn describe(self) -> &'static str {
        match self {
            FddVariant::Sequence => {
                "FDD (sequence): per clip, mean over upper-face vertices of std_t ‖x − template‖², GT − prediction, averaged over clips (CodeTalker/ProbTalk3D), m²"
            }
            FddVariant::Pooled => {
                "FDD (pooled): std over all test frames of (x − template) per upper-face vertex and coordinate, mean |std_gt − std_pred| (paper's code), m"
            }
        }
    }
}

/// Per-clip statistics; [`Evaluator`] merges them.
#[derive(Debug, Clone, Serialize)]
pub struct ClipMetrics {
    pub frames: usize,
    pub samples: usize,
    pub mve: f64,
    pub lve: f64,
    pub fdd_sequence: f64,
    pub mee: Option<f64>,
    pub ce: Option<f64>,
    pub diversity: Option<f64>,
    #[serde(skip)]
    sum_ve: f64,
    #[serde(skip)]
    sum_lve: f64,
    #[serde(skip)]
    sum_mee: f64,
    /// Per upper-face vertex and coordinate: Σm, Σm² for GT and prediction.
    #[serde(skip)]
    moments: Vec<[f64; 4]>,
}

/// Metrics over a test set.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub mve: f64,
    pub lve: f64,
    pub fdd_sequence: f64,
    pub fdd_pooled: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mee: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ce: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub diversity: Option<f64>,
    pub clips: usize,
    pub frames: usize,
    pub samples: usize,
    pub seed: u64,
    pub units: Units,
}

/// SI units of each field of a [`Report`].
#[derive(Debug, Clone, Serialize)]
pub struct Units {
    pub mve: &'static str,
    pub lve: &'static str,
    pub fdd_sequence: &'static str,
    pub fdd_pooled: &'static str,
    pub mee: &'static str,
    pub ce: &'static str,
    pub diversity: &'static str,
}

const UNITS: Units = Units {
    mve: "m",
    lve: "m^2",
    fdd_sequence: "m^2",
    fdd_pooled: "m",
    mee: "m^2",
    ce: "m^2",
    diversity: "m",
};

/// The paper's Table 1 prints each metric as a multiple of 10^k (labelled "mm"; the values
/// are the SI values of SPEC.md §7 scaled): these are the k.
pub const PAPER_SCALE: [(&str, i32); 6] = [
    ("MVE", -3),
    ("LVE", -4),
    ("FDD", -4),
    ("MEE", -4),
    ("CE", -4),
    ("Diversity", -3),
];

impl Report {
    /// Rows of (name, SI value, SI unit, value in the paper's ×10^k convention, k).
    pub fn rows(&self, fdd: FddVariant) -> Vec<(&'static str, Option<f64>, &'static str, i32)> {
        let fdd_value = match fdd {
            FddVariant::Sequence => self.fdd_sequence,
            FddVariant::Pooled => self.fdd_pooled,
        };
        let fdd_unit = match fdd {
            FddVariant::Sequence => UNITS.fdd_sequence,
            FddVariant::Pooled => UNITS.fdd_pooled,
        };
        let vals = [
            Some(self.mve),
            Some(self.lve),
            Some(fdd_value),
            self.mee,
            self.ce,
            self.diversity,
        ];
        let units = [
            UNITS.mve,
            UNITS.lve,
            fdd_unit,
            UNITS.mee,
            UNITS.ce,
            UNITS.diversity,
        ];
        PAPER_SCALE
            .iter()
            .zip(vals)
            .zip(units)
            .map(|((&(n, k), v), u)| (n, v, u, k))
            .collect()
    }

    /// A plain-text table with SI values and the paper's scale side by side.
    pub fn table(&self, fdd: FddVariant) -> String {
        let mut s = format!(
            "{:<10} {:>14} {:<5} {:>12}\n",
            "metric", "SI value", "unit", "paper scale"
        );
        for (n, v, u, k) in self.rows(fdd) {
            match v {
                Some(v) => s.push_str(&format!(
                    "{n:<10} {v:>14.6e} {u:<5} {:>8.4} ×10^{k}\n",
                    v / 10f64.powi(k)
                )),
                None => s.push_str(&format!("{n:<10} {:>14} {u:<5}\n", "n/a (1 sample)")),
            }
        }
        s.push_str(&format!("{}\n", fdd.describe()));
        s
    }
}

/// Accumulates metrics over clips.
#[derive(Debug, Clone)]
pub struct Evaluator {
    n_verts: usize,
    template: Vec<f32>,
    lips: Vec<usize>,
    upper: Vec<usize>,
    seed: u64,
    /// Per-clip scalars (the pooled-FDD moments are summed into `moments` instead).
    clips: Vec<ClipMetrics>,
    moments: Vec<[f64; 4]>,
}

fn sq_dist(a: &[f32], b: &[f32]) -> f64 {
    let dx = a[0] as f64 - b[0] as f64;
    let dy = a[1] as f64 - b[1] as f64;
    let dz = a[2] as f64 - b[2] as f64;
    dx * dx + dy * dy + dz * dz
}

impl Evaluator {
    /// `template` is `V × 3`; `lips` and `upper` index into the V vertices. `seed` fixes the
    /// random halves of Diversity (clip `i` uses its own stream, so order does not matter).
    pub fn new(
        template: Vec<f32>,
        lips: Vec<usize>,
        upper: Vec<usize>,
        seed: u64,
    ) -> Result<Self, MetricsError> {
        if template.is_empty() || !template.len().is_multiple_of(3) {
            return Err(input(
                "template",
                format!("{} values is not (V, 3)", template.len()),
            ));
        }
        let n_verts = template.len() / 3;
        if let Some(x) = template.iter().find(|x| !x.is_finite()) {
            return Err(input("template", format!("non-finite value {x}")));
        }
        for (name, idx) in [("lip indices", &lips), ("upper-face indices", &upper)] {
            if idx.is_empty() {
                return Err(input(name, "empty".into()));
            }
            if let Some(&i) = idx.iter().find(|&&i| i >= n_verts) {
                return Err(input(
                    name,
                    format!("index {i} out of range for {n_verts} vertices"),
                ));
            }
        }
        let n_upper = upper.len();
        Ok(Self {
            n_verts,
            template,
            lips,
            upper,
            seed,
            clips: Vec::new(),
            moments: vec![[0.0; 4]; n_upper * 3],
        })
    }

    pub fn n_verts(&self) -> usize {
        self.n_verts
    }

    /// The sample order whose first and second halves Diversity pairs, for clip `clip_index`.
    pub fn halves(&self, clip_index: u64, samples: usize) -> Vec<usize> {
        let mut order: Vec<usize> = (0..samples).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(clip_index);
        order.shuffle(&mut rng);
        order
    }

    fn check(&self, what: &str, v: &[f32]) -> Result<usize, MetricsError> {
        let per = self.n_verts * 3;
        if v.is_empty() || !v.len().is_multiple_of(per) {
            return Err(input(
                what,
                format!(
                    "{} values is not (T, {}, 3) for the template's {} vertices",
                    v.len(),
                    self.n_verts,
                    self.n_verts
                ),
            ));
        }
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(input(what, format!("non-finite value at element {i}")));
        }
        Ok(v.len() / per)
    }

    /// Metrics of one clip: ground truth `(T, V, 3)` and S ≥ 1 predictions of the same shape.
    /// `clip_index` selects the clip's random stream for Diversity.
    pub fn clip(
        &self,
        clip_index: u64,
        gt: &[f32],
        samples: &[&[f32]],
    ) -> Result<ClipMetrics, MetricsError> {
        let t = self.check_clip(gt, samples)?;
        let pred = samples[0];
        let (sum_ve, sum_lve) = self.errors(gt, pred, t);
        let fdd_sequence = self.motion_std(gt, t) - self.motion_std(pred, t);
        let moments = self.fdd_moments(gt, pred, t);
        let s = samples.len();
        let (mut sum_mee, mut mee, mut ce, mut diversity) = (0.0, None, None, None);
        if s >= 2 {
            sum_mee = self.sum_mee(gt, samples, t);
            mee = Some(sum_mee / t as f64);
            // CE: the best sample's clip LVE.
            let per = self.n_verts * 3;
            ce = samples
                .par_iter()
                .map(|smp| {
                    (0..t)
                        .map(|f| {
                            self.lip_max(&gt[f * per..(f + 1) * per], &smp[f * per..(f + 1) * per])
                        })
                        .sum::<f64>()
                        / t as f64
                })
                .reduce_with(f64::min);
            diversity = Some(crate::diversity(samples, &self.halves(clip_index, s)));
        }
        Ok(ClipMetrics {
            frames: t,
            samples: s,
            mve: sum_ve / (t * self.n_verts) as f64,
            lve: sum_lve / t as f64,
            fdd_sequence,
            mee,
            ce,
            diversity,
            sum_ve,
            sum_lve,
            sum_mee,
            moments,
        })
    }

    /// The clip's frame count, when the ground truth and every sample are finite `(T, V, 3)`.
    fn check_clip(&self, gt: &[f32], samples: &[&[f32]]) -> Result<usize, MetricsError> {
        let t = self.check("ground truth", gt)?;
        if samples.is_empty() {
            return Err(input("prediction", "no samples".into()));
        }
        for (i, s) in samples.iter().enumerate() {
            let ts = self.check(&format!("prediction sample {i}"), s)?;
            if ts != t {
                return Err(input(
                    &format!("prediction sample {i}"),
                    format!("{ts} frames, ground truth has {t}"),
                ));
            }
        }
        Ok(t)
    }

    /// The largest squared lip-vertex error of one frame.
    fn lip_max(&self, a: &[f32], b: &[f32]) -> f64 {
        self.lips
            .iter()
            .map(|&v| sq_dist(&a[v * 3..v * 3 + 3], &b[v * 3..v * 3 + 3]))
            .fold(0.0f64, f64::max)
    }

    /// Over the frames: `(Σ_f Σ_v ‖x − x̂‖, Σ_f max_lip ‖x − x̂‖²)`.
    fn errors(&self, gt: &[f32], pred: &[f32], t: usize) -> (f64, f64) {
        let per = self.n_verts * 3;
        let per_frame: Vec<(f64, f64)> = (0..t)
            .into_par_iter()
            .map(|f| {
                let (a, b) = (&gt[f * per..(f + 1) * per], &pred[f * per..(f + 1) * per]);
                let ve: f64 = (0..self.n_verts)
                    .map(|v| sq_dist(&a[v * 3..v * 3 + 3], &b[v * 3..v * 3 + 3]).sqrt())
                    .sum();
                (ve, self.lip_max(a, b))
            })
            .collect();
        let sum_ve: f64 = per_frame.iter().map(|p| p.0).sum();
        let sum_lve: f64 = per_frame.iter().map(|p| p.1).sum();
        (sum_ve, sum_lve)
    }

    /// FDD's sequence form, one side: the mean over upper-face vertices of the std over time
    /// of the squared displacement norm from the template.
    fn motion_std(&self, x: &[f32], t: usize) -> f64 {
        let per = self.n_verts * 3;
        let mut acc = 0.0;
        for &v in &self.upper {
            let tv = &self.template[v * 3..v * 3 + 3];
            let d: Vec<f64> = (0..t)
                .map(|f| sq_dist(&x[f * per + v * 3..f * per + v * 3 + 3], tv))
                .collect();
            acc += std(&d);
        }
        acc / self.upper.len() as f64
    }

    /// FDD's pooled form: per upper vertex and coordinate, Σ g, Σ g², Σ p, Σ p² of the
    /// displacements from the template.
    fn fdd_moments(&self, gt: &[f32], pred: &[f32], t: usize) -> Vec<[f64; 4]> {
        let per = self.n_verts * 3;
        let mut moments = vec![[0.0f64; 4]; self.upper.len() * 3];
        for f in 0..t {
            for (ui, &v) in self.upper.iter().enumerate() {
                for c in 0..3 {
                    let tv = self.template[v * 3 + c] as f64;
                    let g = gt[f * per + v * 3 + c] as f64 - tv;
                    let p = pred[f * per + v * 3 + c] as f64 - tv;
                    let m = &mut moments[ui * 3 + c];
                    m[0] += g;
                    m[1] += g * g;
                    m[2] += p;
                    m[3] += p * p;
                }
            }
        }
        moments
    }

    /// MEE's sum over frames: the lip error against the mean of the samples.
    fn sum_mee(&self, gt: &[f32], samples: &[&[f32]], t: usize) -> f64 {
        let (per, s) = (self.n_verts * 3, samples.len());
        (0..t)
            .into_par_iter()
            .map(|f| {
                let a = &gt[f * per..(f + 1) * per];
                self.lips
                    .iter()
                    .map(|&v| {
                        let mut m = [0.0f64; 3];
                        for smp in samples {
                            for c in 0..3 {
                                m[c] += smp[f * per + v * 3 + c] as f64 / s as f64;
                            }
                        }
                        (0..3)
                            .map(|c| (a[v * 3 + c] as f64 - m[c]).powi(2))
                            .sum::<f64>()
                    })
                    .fold(0.0f64, f64::max)
            })
            .sum()
    }

    /// Computes one clip and adds it to the totals; returns its own metrics.
    pub fn add_clip(
        &mut self,
        gt: &[f32],
        samples: &[&[f32]],
    ) -> Result<ClipMetrics, MetricsError> {
        let mut c = self.clip(self.clips.len() as u64, gt, samples)?;
        if let Some(first) = self.clips.first()
            && (first.samples >= 2) != (c.samples >= 2)
        {
            return Err(input(
                "prediction",
                format!(
                    "{} samples, earlier clips had {}: every clip needs the same kind of prediction",
                    c.samples, first.samples
                ),
            ));
        }
        for (acc, x) in self.moments.iter_mut().zip(&c.moments) {
            for k in 0..4 {
                acc[k] += x[k];
            }
        }
        // The moments are pooled above and nowhere else: neither the kept copy nor the
        // caller's (`eval` keeps one per clip in `per_clip.json`) holds them.
        c.moments = Vec::new();
        self.clips.push(c.clone());
        Ok(c)
    }

    /// Merges everything added so far.
    pub fn finish(&self) -> Result<Report, MetricsError> {
        if self.clips.is_empty() {
            return Err(input("test set", "no clips were added".into()));
        }
        let n = self.clips.len() as f64;
        let frames: usize = self.clips.iter().map(|c| c.frames).sum();
        let sum = |f: &dyn Fn(&ClipMetrics) -> f64| self.clips.iter().map(f).sum::<f64>();
        let mve = sum(&|c| c.sum_ve) / (frames * self.n_verts) as f64;
        let lve = sum(&|c| c.sum_lve) / frames as f64;
        let fdd_sequence = sum(&|c| c.fdd_sequence) / n;
        let m = &self.moments;
        let nf = frames as f64;
        let sd = |s: f64, s2: f64| ((s2 / nf) - (s / nf).powi(2)).max(0.0).sqrt();
        let fdd_pooled = m
            .iter()
            .map(|x| (sd(x[0], x[1]) - sd(x[2], x[3])).abs())
            .sum::<f64>()
            / m.len() as f64;
        let multi = self.clips[0].samples >= 2;
        Ok(Report {
            mve,
            lve,
            fdd_sequence,
            fdd_pooled,
            mee: multi.then(|| sum(&|c| c.sum_mee) / frames as f64),
            ce: multi.then(|| sum(&|c| c.ce.unwrap_or(0.0)) / n),
            diversity: multi.then(|| sum(&|c| c.diversity.unwrap_or(0.0)) / n),
            clips: self.clips.len(),
            frames,
            samples: self.clips.iter().map(|c| c.samples).min().unwrap_or(0),
            seed: self.seed,
            units: UNITS,
        })
    }
}

/// Diversity of one clip: samples `order[j]` and `order[S/2 + j]` are paired; the mean
/// vertex distance over pairs, frames and vertices.
pub fn diversity(samples: &[&[f32]], order: &[usize]) -> f64 {
    let half = order.len() / 2;
    let n = samples[0].len() / 3;
    let total: f64 = (0..half)
        .into_par_iter()
        .map(|j| {
            let (a, b) = (samples[order[j]], samples[order[half + j]]);
            (0..n)
                .map(|k| sq_dist(&a[k * 3..k * 3 + 3], &b[k * 3..k * 3 + 3]).sqrt())
                .sum::<f64>()
        })
        .sum();
    total / (half * n) as f64
}

/// Population standard deviation (NumPy's default, ddof = 0).
fn std(x: &[f64]) -> f64 {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two vertices, both lips and upper face; template at the origin.
    fn eval2() -> Evaluator {
        Evaluator::new(vec![0.0; 6], vec![0, 1], vec![0, 1], 0).unwrap()
    }

    #[test]
    fn hand_computed_single_sample() {
        let e = eval2();
        // Two frames. Vertex 0 is off by (3, 4, 0) in frame 0, vertex 1 by (0, 0, 1) in frame 1.
        let gt = vec![0.0f32; 12];
        let mut pred = vec![0.0f32; 12];
        pred[0] = 3.0;
        pred[1] = 4.0;
        pred[6 + 5] = 1.0;
        let c = e.clip(0, &gt, &[&pred]).unwrap();
        assert!((c.mve - (5.0 + 1.0) / 4.0).abs() < 1e-12);
        assert!((c.lve - (25.0 + 1.0) / 2.0).abs() < 1e-12);
        // GT does not move: its std is 0. Prediction: vertex 0's ‖d‖² = 25, 0 → std 12.5;
        // vertex 1's: 0, 1 → std 0.5. Mean 6.5; FDD = 0 − 6.5.
        assert!((c.fdd_sequence + 6.5).abs() < 1e-12);
        assert!(c.mee.is_none() && c.ce.is_none() && c.diversity.is_none());
    }

    #[test]
    fn hand_computed_samples() {
        let e = eval2();
        let gt = vec![0.0f32; 6];
        let mut a = vec![0.0f32; 6];
        let mut b = vec![0.0f32; 6];
        a[0] = 2.0; // sample a: vertex 0 at x = 2
        b[0] = -2.0; // sample b: vertex 0 at x = −2
        b[3] = 1.0;
        let c = e.clip(0, &gt, &[&a, &b]).unwrap();
        // Mean of samples: vertex 0 at 0, vertex 1 at 0.5 → MEE = 0.25.
        assert!((c.mee.unwrap() - 0.25).abs() < 1e-12);
        // LVE(a) = 4, LVE(b) = 4 → CE = 4.
        assert!((c.ce.unwrap() - 4.0).abs() < 1e-12);
        // One pair: distances 4 and 1 over two vertices → 2.5.
        assert!((c.diversity.unwrap() - 2.5).abs() < 1e-12);
    }

    #[test]
    fn pooled_fdd_and_merging() {
        let mut e = Evaluator::new(vec![0.0; 3], vec![0], vec![0], 0).unwrap();
        // Clip 1: GT x = 0, 2 (std 1), prediction constant. Clip 2: GT constant 1.
        e.add_clip(
            &[0.0, 0.0, 0.0, 2.0, 0.0, 0.0],
            &[&[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]],
        )
        .unwrap();
        e.add_clip(&[1.0, 0.0, 0.0], &[&[1.0, 0.0, 0.0]]).unwrap();
        let r = e.finish().unwrap();
        // Pooled GT x: 0, 2, 1 → std sqrt(2/3); prediction 1, 1, 1 → 0. y and z: 0.
        assert!((r.fdd_pooled - (2.0f64 / 3.0).sqrt() / 3.0).abs() < 1e-12);
        assert_eq!((r.clips, r.frames), (2, 3));
        // MVE pooled over frames: errors 1, 1, 0 over 3 frames × 1 vertex.
        assert!((r.mve - 2.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn bad_input_is_reported() {
        assert!(
            Evaluator::new(vec![0.0; 6], vec![2], vec![0], 0)
                .unwrap_err()
                .to_string()
                .contains("index 2")
        );
        let e = eval2();
        let err = e.clip(0, &[0.0; 7], &[&[0.0; 7]]).unwrap_err().to_string();
        assert!(
            err.contains("ground truth") && err.contains("(T, 2, 3)"),
            "{err}"
        );
        let mut nan = vec![0.0f32; 6];
        nan[4] = f32::NAN;
        let err = e.clip(0, &[0.0; 6], &[&nan]).unwrap_err().to_string();
        assert!(
            err.contains("non-finite") && err.contains("element 4"),
            "{err}"
        );
        let err = e.clip(0, &[0.0; 6], &[&[0.0; 12]]).unwrap_err().to_string();
        assert!(err.contains("2 frames"), "{err}");
    }
}
