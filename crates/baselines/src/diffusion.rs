//! FaceDiffuser's diffusion (BASELINES.md §3.3, §3.6): the cosine schedule in f64, the forward
//! process, and the two samplers — DDPM ancestral over all steps and DDIM (η = 0) from a
//! skipped start — written for a denoiser that predicts the clean sample x₀.

use burn::tensor::{Tensor, TensorData};
use serde::{Deserialize, Serialize};

/// `ᾱ(u) = cos²((u + 0.008)/1.008 · π/2)`.
fn alpha_bar_fn(u: f64) -> f64 {
    ((u + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2)
        .cos()
        .powi(2)
}

/// The schedule's per-step quantities, indexed by step `0..n`.
#[derive(Debug, Clone)]
pub struct Schedule {
    pub betas: Vec<f64>,
    pub alpha_bar: Vec<f64>,
    /// `ᾱ_{t−1}`, with `ᾱ_{−1} = 1`.
    pub alpha_bar_prev: Vec<f64>,
    /// log of the posterior variance `β̃_t = β_t(1−ᾱ_{t−1})/(1−ᾱ_t)`, entry 0 replaced by
    /// entry 1 (it is 0 there).
    pub posterior_log_variance: Vec<f64>,
}

impl Schedule {
    /// `β_i = min(1 − ᾱ((i+1)/N)/ᾱ(i/N), 0.999)`, `ᾱ_t = Π(1−β)`.
    pub fn cosine(n: usize) -> Self {
        let betas: Vec<f64> = (0..n)
            .map(|i| {
                let (a, b) = (i as f64 / n as f64, (i + 1) as f64 / n as f64);
                (1.0 - alpha_bar_fn(b) / alpha_bar_fn(a)).min(0.999)
            })
            .collect();
        let mut alpha_bar = Vec::with_capacity(n);
        let mut acc = 1.0;
        for b in &betas {
            acc *= 1.0 - b;
            alpha_bar.push(acc);
        }
        let alpha_bar_prev: Vec<f64> = std::iter::once(1.0)
            .chain(alpha_bar.iter().copied())
            .take(n)
            .collect();
        let var: Vec<f64> = (0..n)
            .map(|t| betas[t] * (1.0 - alpha_bar_prev[t]) / (1.0 - alpha_bar[t]))
            .collect();
        let posterior_log_variance = (0..n)
            .map(|t| {
                let v = if t == 0 && n > 1 { var[1] } else { var[t] };
                v.ln()
            })
            .collect();
        Self {
            betas,
            alpha_bar,
            alpha_bar_prev,
            posterior_log_variance,
        }
    }

    pub fn steps(&self) -> usize {
        self.betas.len()
    }

    /// `x_t = √ᾱ_t·x₀ + √(1−ᾱ_t)·ε` for clips `(B, T, V)`, one step per clip.
    pub fn q_sample(&self, x0: Tensor<3>, steps: &[usize], noise: Tensor<3>) -> Tensor<3> {
        let device = x0.device();
        let per_clip = |f: &dyn Fn(usize) -> f64| {
            let v: Vec<f32> = steps.iter().map(|&t| f(t) as f32).collect();
            Tensor::<3>::from_data(TensorData::new(v, [steps.len(), 1, 1]), &device)
        };
        let a = per_clip(&|t| self.alpha_bar[t].sqrt());
        let b = per_clip(&|t| (1.0 - self.alpha_bar[t]).sqrt());
        x0 * a + noise * b
    }

    /// DDPM ancestral step from x_t given x̂₀: the posterior mean `c1·x̂₀ + c2·x_t` plus
    /// `[t>0]·exp(½ log β̃_t)·z` (coefficients in f64).
    pub fn ddpm_step(&self, x_t: Tensor<3>, x0: Tensor<3>, t: usize, z: Tensor<3>) -> Tensor<3> {
        let (ab, abp, beta) = (self.alpha_bar[t], self.alpha_bar_prev[t], self.betas[t]);
        let c1 = beta * abp.sqrt() / (1.0 - ab);
        let c2 = (1.0 - abp) * (1.0 - beta).sqrt() / (1.0 - ab);
        let sd = if t > 0 {
            (0.5 * self.posterior_log_variance[t]).exp()
        } else {
            0.0
        };
        x0 * c1 + x_t * c2 + z * sd
    }

    /// DDIM (η = 0) step from x_t given x̂₀:
    /// `ε̂ = (x_t/√ᾱ_t − x̂₀)/√(1/ᾱ_t − 1)`, `x_{t−1} = √ᾱ_{t−1}·x̂₀ + √(1−ᾱ_{t−1})·ε̂`,
    /// i.e. `c_x0·x̂₀ + c_xt·x_t` with the coefficients in f64.
    pub fn ddim_step(&self, x_t: Tensor<3>, x0: Tensor<3>, t: usize) -> Tensor<3> {
        let (ab, abp) = (self.alpha_bar[t], self.alpha_bar_prev[t]);
        let rm = (1.0 / ab - 1.0).sqrt();
        let k = (1.0 - abp).sqrt() / rm;
        x0 * (abp.sqrt() - k) + x_t * (k / ab.sqrt())
    }
}

/// How FaceDiffuser samples (§3.6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Sampler {
    /// DDPM ancestral sampling over all steps from `x_{N−1} ~ N(0, I)` (original, benchmark).
    Ddpm,
    /// DDIM, η = 0, starting at step `start` from `√(1−ᾱ_start)·z` (a q-sample of zeros) —
    /// ProbTalk3D's 3DMEAD evaluation: `start` 99 ("skip 900" of 1000).
    Ddim { start: usize },
}

impl Sampler {
    /// The steps visited, highest first, and the scale of the starting noise.
    pub fn plan(self, s: &Schedule) -> (Vec<usize>, f64) {
        match self {
            Sampler::Ddpm => ((0..s.steps()).rev().collect(), 1.0),
            Sampler::Ddim { start } => {
                let start = start.min(s.steps().saturating_sub(1));
                (
                    (0..=start).rev().collect(),
                    (1.0 - s.alpha_bar[start]).sqrt(),
                )
            }
        }
    }
}
