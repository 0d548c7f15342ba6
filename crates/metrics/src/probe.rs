//! A small, reproducible classifier for measuring control: ridge regression onto one-hot
//! targets (±1) in its dual form, on standardised features, predicting the arg-max class.
//! Used by `eval` to ask whether a generation shows the emotion (or the subject) it was asked
//! for; nothing here knows about models.
//!
//! Fit: features standardised with the training mean and standard deviation (a feature that
//! never varies is dropped); `K = X Xᵀ / p`, `A = (K + λ I)⁻¹ Y` with
//! `λ = ridge · mean(diag K)`; score of `x`: `(x Xᵀ / p) A`.

/// Per-clip motion features from a vertex sequence `(T, V, 3)`: for each vertex of `region`
/// and each coordinate, the mean and the standard deviation over time of its displacement
/// from `neutral (V, 3)`.
pub fn motion_features(verts: &[f32], neutral: &[f32], region: &[usize]) -> Vec<f64> {
    let v3 = neutral.len();
    let frames = verts.len().checked_div(v3).unwrap_or(0);
    let n = frames.max(1) as f64;
    let mut out = Vec::with_capacity(region.len() * 6);
    for &i in region {
        for k in 0..3 {
            let j = i * 3 + k;
            if j >= v3 {
                out.extend([0.0, 0.0]);
                continue;
            }
            let (mut s, mut sq) = (0.0f64, 0.0f64);
            for f in 0..frames {
                let d = (verts[f * v3 + j] - neutral[j]) as f64;
                s += d;
                sq += d * d;
            }
            let m = s / n;
            out.push(m);
            out.push((sq / n - m * m).max(0.0).sqrt());
        }
    }
    out
}

#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum ProbeError {
    #[error("no training examples")]
    Empty,
    #[error("feature vectors differ in length ({0} vs {1})")]
    Width(usize, usize),
    #[error("label {0} is outside the {1} classes")]
    Label(usize, usize),
    #[error("the ridge system is singular")]
    Singular,
}

/// A fitted classifier.
#[derive(Debug, Clone)]
pub struct RidgeClassifier {
    mean: Vec<f64>,
    scale: Vec<f64>,
    keep: Vec<usize>,
    train: Vec<Vec<f64>>,
    alpha: Vec<Vec<f64>>,
    classes: usize,
}

impl RidgeClassifier {
    /// Fits on `features` (one row per example) with `labels` in `0..classes`.
    pub fn fit(
        features: &[Vec<f64>],
        labels: &[usize],
        classes: usize,
        ridge: f64,
    ) -> Result<Self, ProbeError> {
        let n = features.len().min(labels.len());
        if n == 0 {
            return Err(ProbeError::Empty);
        }
        let p = features[0].len();
        for f in features {
            if f.len() != p {
                return Err(ProbeError::Width(f.len(), p));
            }
        }
        if let Some(&l) = labels.iter().find(|&&l| l >= classes) {
            return Err(ProbeError::Label(l, classes));
        }
        let mut mean = vec![0.0; p];
        for f in &features[..n] {
            for (m, x) in mean.iter_mut().zip(f) {
                *m += x / n as f64;
            }
        }
        let mut scale = vec![0.0; p];
        for f in &features[..n] {
            for ((s, x), m) in scale.iter_mut().zip(f).zip(&mean) {
                *s += (x - m).powi(2) / n as f64;
            }
        }
        let scale: Vec<f64> = scale.iter().map(|v| v.sqrt()).collect();
        let keep: Vec<usize> = (0..p).filter(|&j| scale[j] > 1e-12).collect();
        let mut c = Self {
            mean,
            scale,
            keep,
            train: Vec::new(),
            alpha: Vec::new(),
            classes,
        };
        c.train = features[..n].iter().map(|f| c.standardise(f)).collect();
        let width = c.keep.len().max(1) as f64;
        let mut k = vec![vec![0.0; n]; n];
        for i in 0..n {
            for j in 0..=i {
                let d = dot(&c.train[i], &c.train[j]) / width;
                k[i][j] = d;
                k[j][i] = d;
            }
        }
        let lambda = ridge * (0..n).map(|i| k[i][i]).sum::<f64>() / n as f64;
        let lambda = lambda.max(1e-9);
        for (i, row) in k.iter_mut().enumerate() {
            row[i] += lambda;
        }
        let l = cholesky(&k).ok_or(ProbeError::Singular)?;
        c.alpha = (0..classes)
            .map(|class| {
                let y: Vec<f64> = labels[..n]
                    .iter()
                    .map(|&l| if l == class { 1.0 } else { -1.0 })
                    .collect();
                cholesky_solve(&l, &y)
            })
            .collect();
        Ok(c)
    }

    fn standardise(&self, f: &[f64]) -> Vec<f64> {
        self.keep
            .iter()
            .map(|&j| (f.get(j).copied().unwrap_or(0.0) - self.mean[j]) / self.scale[j])
            .collect()
    }

    /// Class scores of one example.
    pub fn scores(&self, f: &[f64]) -> Vec<f64> {
        let x = self.standardise(f);
        let width = self.keep.len().max(1) as f64;
        let kx: Vec<f64> = self.train.iter().map(|t| dot(&x, t) / width).collect();
        (0..self.classes)
            .map(|c| dot(&kx, &self.alpha[c]))
            .collect()
    }

    /// The predicted class.
    pub fn predict(&self, f: &[f64]) -> usize {
        let s = self.scores(f);
        let mut best = 0;
        for (i, &v) in s.iter().enumerate() {
            if v > s[best] {
                best = i;
            }
        }
        best
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Lower-triangular `L` with `L Lᵀ = a`; `None` if `a` is not positive definite.
fn cholesky(a: &[Vec<f64>]) -> Option<Vec<Vec<f64>>> {
    let n = a.len();
    let mut l = vec![vec![0.0; n]; n];
    for i in 0..n {
        for j in 0..=i {
            let s: f64 = (0..j).map(|k| l[i][k] * l[j][k]).sum();
            if i == j {
                let d = a[i][i] - s;
                if d <= 0.0 {
                    return None;
                }
                l[i][j] = d.sqrt();
            } else {
                l[i][j] = (a[i][j] - s) / l[j][j];
            }
        }
    }
    Some(l)
}

fn cholesky_solve(l: &[Vec<f64>], b: &[f64]) -> Vec<f64> {
    let n = l.len();
    let mut y = vec![0.0; n];
    for i in 0..n {
        let s: f64 = (0..i).map(|k| l[i][k] * y[k]).sum();
        y[i] = (b[i] - s) / l[i][i];
    }
    let mut x = vec![0.0; n];
    for i in (0..n).rev() {
        let s: f64 = (i + 1..n).map(|k| l[k][i] * x[k]).sum();
        x[i] = (y[i] - s) / l[i][i];
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against numpy (tools/probe_reference.py prints these): X = [[0,0],[1,0],[0,1],[1,1]]
    /// standardised, labels [0,1,1,0] (xor is not linear, so the scores are not ±1).
    #[test]
    fn dual_ridge_matches_the_closed_form() {
        let x = vec![
            vec![0.0, 0.0],
            vec![1.0, 0.0],
            vec![0.0, 2.0],
            vec![1.0, 3.0],
        ];
        let y = [0, 1, 1, 0];
        let c = RidgeClassifier::fit(&x, &y, 2, 0.5).unwrap();
        let s = c.scores(&[0.5, 1.0]);
        let expected = PROBE_REFERENCE;
        for (a, b) in s.iter().zip(expected) {
            assert!((a - b).abs() < 1e-9, "{s:?} vs {expected:?}");
        }
    }

    const PROBE_REFERENCE: [f64; 2] = [-0.030_349_013_657_056_105, 0.030_349_013_657_056_105];

    #[test]
    fn separable_clusters_are_recovered() {
        let mut x = Vec::new();
        let mut y = Vec::new();
        for c in 0..3 {
            for k in 0..10 {
                let mut f = vec![0.0; 5];
                f[c] = 1.0 + 0.01 * k as f64;
                f[4] = k as f64 * 0.1; // nuisance
                x.push(f);
                y.push(c);
            }
        }
        let clf = RidgeClassifier::fit(&x, &y, 3, 0.1).unwrap();
        for (f, &l) in x.iter().zip(&y) {
            assert_eq!(clf.predict(f), l);
        }
        assert_eq!(clf.predict(&[0.0, 0.0, 1.2, 0.0, 0.3]), 2);
    }

    #[test]
    fn bad_input_is_refused() {
        assert_eq!(
            RidgeClassifier::fit(&[], &[], 2, 0.1).unwrap_err(),
            ProbeError::Empty
        );
        assert_eq!(
            RidgeClassifier::fit(&[vec![1.0], vec![1.0, 2.0]], &[0, 1], 2, 0.1).unwrap_err(),
            ProbeError::Width(2, 1)
        );
        assert_eq!(
            RidgeClassifier::fit(&[vec![1.0]], &[3], 2, 0.1).unwrap_err(),
            ProbeError::Label(3, 2)
        );
    }

    #[test]
    fn features_are_mean_and_std_of_displacement() {
        // One vertex, two frames: x displacements 1 and 3 → mean 2, std 1.
        let neutral = [0.0f32, 0.0, 0.0];
        let verts = [1.0f32, 0.0, 0.0, 3.0, 0.0, 0.0];
        let f = motion_features(&verts, &neutral, &[0]);
        assert_eq!(f, vec![2.0, 1.0, 0.0, 0.0, 0.0, 0.0]);
    }
}
