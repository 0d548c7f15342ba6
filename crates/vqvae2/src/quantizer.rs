//! Vector quantizer: nearest code by Euclidean distance, straight-through gradients, the
//! codebook/commitment loss, temperature sampling, and code-usage statistics.

use burn::module::{Module, Param};
use burn::tensor::{Device, Distribution, Int, Tensor, TensorData};
use rand::Rng;

/// A codebook of `K` codes of width `D`.
#[derive(Module, Debug)]
pub struct Quantizer {
    /// `(K, D)`, initialised uniform(−1/K, 1/K).
    pub codebook: Param<Tensor<2>>,
}

/// What quantizing a batch gives.
#[derive(Debug, Clone)]
pub struct Quantized {
    /// `(B, T, D)` quantized latents with straight-through gradients to `z`.
    pub q: Tensor<3>,
    /// `(B, T)` code indices.
    pub indices: Tensor<2, Int>,
    /// `‖sg(z) − q‖² + β‖z − sg(q)‖²` over valid frames, divided by `D × valid count`.
    pub loss: Tensor<1>,
}

/// How the codebook is being used.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CodeUsage {
    /// `exp(entropy)` of the code histogram: 1 = one code used, K = all used equally.
    pub perplexity: f64,
    /// Share of codes never chosen.
    pub dead_share: f64,
}

impl Quantizer {
    pub fn new(codes: usize, dim: usize, device: &Device) -> Self {
        let r = 1.0 / codes as f64;
        Self {
            codebook: Param::from_tensor(Tensor::random(
                [codes, dim],
                Distribution::Uniform(-r, r),
                device,
            )),
        }
    }

    pub fn codes(&self) -> usize {
        self.codebook.val().dims()[0]
    }

    /// Squared distances `‖z‖² − 2 z Cᵀ + ‖C‖²`: (N, D) → (N, K).
    pub fn squared_distances(&self, z: Tensor<2>) -> Tensor<2> {
        let c = self.codebook.val();
        let zz = z.clone().square().sum_dim(1); // (N, 1)
        let cc = c.clone().square().sum_dim(1).reshape([1, self.codes()]); // (1, K)
        zz + cc - z.matmul(c.transpose()) * 2.0
    }

    /// Nearest code for each row: (N, D) → (N,).
    pub fn nearest(&self, z: Tensor<2>) -> Tensor<1, Int> {
        let [n, _] = z.dims();
        self.squared_distances(z).argmin(1).reshape([n])
    }

    /// Codes `(N,)` → vectors `(N, D)`.
    pub fn lookup(&self, indices: Tensor<1, Int>) -> Tensor<2> {
        self.codebook.val().select(0, indices)
    }

    /// Quantizes `z (B, T, D)` with arg-min codes; `valid (B, T, 1)` masks the loss.
    pub fn forward(&self, z: Tensor<3>, valid: &Tensor<3>, beta: f64) -> Quantized {
        let [b, t, d] = z.dims();
        let flat = z.clone().reshape([b * t, d]);
        let idx = self.nearest(flat.clone().detach());
        self.quantize_with(z, idx.reshape([b, t]), valid, beta)
    }

    /// Quantizes with given codes (arg-min or sampled).
    pub fn quantize_with(
        &self,
        z: Tensor<3>,
        indices: Tensor<2, Int>,
        valid: &Tensor<3>,
        beta: f64,
    ) -> Quantized {
        let [b, t, d] = z.dims();
        let q = self
            .lookup(indices.clone().reshape([b * t]))
            .reshape([b, t, d]);
        let count = valid.clone().sum().clamp_min(1.0) * d as f64;
        let codebook =
            ((z.clone().detach() - q.clone()).square() * valid.clone()).sum() / count.clone();
        let commit = ((z.clone() - q.clone().detach()).square() * valid.clone()).sum() / count;
        let loss = codebook + commit * beta;
        // Straight-through: the value of q, the gradient of z.
        let q = z.clone() + (q - z).detach();
        Quantized { q, indices, loss }
    }

    /// Samples codes from `softmax(−‖z − c‖ / τ)` (plain, not squared, distances, as
    /// `torch.cdist` gives them): (N, D) → (N,) indices, drawn on the host from `rng`.
    pub fn sample<R: Rng>(&self, z: Tensor<2>, tau: f64, rng: &mut R) -> Vec<usize> {
        self.sample_per_item(z, tau, std::slice::from_mut(rng))
    }

    /// As [`Quantizer::sample`] for a batch of items with one random stream each: the N rows
    /// are `rngs.len()` equal runs, and run `i` draws from `rngs[i]` in row order, so an item
    /// gets the same codes in a batch as alone.
    pub fn sample_per_item<R: Rng>(&self, z: Tensor<2>, tau: f64, rngs: &mut [R]) -> Vec<usize> {
        let [n, _] = z.dims();
        let k = self.codes();
        let items = rngs.len().max(1);
        assert!(
            n.is_multiple_of(items),
            "{n} rows do not split into {items} items"
        );
        let per_item = n / items;
        let d2 = self
            .squared_distances(z)
            .into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .expect("f32");
        let mut out = Vec::with_capacity(n);
        let mut p = vec![0.0f64; k];
        for (r, row) in d2.chunks_exact(k).enumerate() {
            let rng = &mut rngs[r / per_item.max(1)];
            let logits: Vec<f64> = row
                .iter()
                .map(|&x| -(x.max(0.0) as f64).sqrt() / tau)
                .collect();
            let m = logits.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let mut total = 0.0;
            for (pi, &l) in p.iter_mut().zip(&logits) {
                *pi = (l - m).exp();
                total += *pi;
            }
            let mut u = rng.r#gen::<f64>() * total;
            let mut pick = k - 1;
            for (i, &pi) in p.iter().enumerate() {
                if u < pi {
                    pick = i;
                    break;
                }
                u -= pi;
            }
            out.push(pick);
        }
        out
    }

    /// Dead-code reset (not in the reference; opt-in via `TrainConfig::code_reset`): every code
    /// with `counts[k] == 0` is moved onto a randomly drawn row of `candidates` (recent
    /// pre-quantisation latents, `N × D`). The parameter keeps its id, so optimiser state
    /// stays attached. Returns how many codes moved.
    pub fn reset_dead(
        &mut self,
        counts: &[usize],
        candidates: &[f32],
        rng: &mut impl Rng,
    ) -> usize {
        let k = self.codes();
        let [_, d] = self.codebook.val().dims();
        let n = candidates.len() / d.max(1);
        if n == 0 || counts.len() != k {
            return 0;
        }
        let mut values = self
            .codebook
            .val()
            .into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .expect("f32 codebook");
        let mut moved = 0;
        for (code, &c) in counts.iter().enumerate() {
            if c == 0 {
                let row = rng.gen_range(0..n);
                values[code * d..(code + 1) * d]
                    .copy_from_slice(&candidates[row * d..(row + 1) * d]);
                moved += 1;
            }
        }
        if moved > 0 {
            self.codebook = self.codebook.clone().map(|old| {
                let device = old.device();
                let t = Tensor::from_data(TensorData::new(values, [k, d]), &device);
                if old.is_autodiff() {
                    t.require_grad()
                } else {
                    t
                }
            });
        }
        moved
    }

    /// Codes of valid frames → perplexity and share of dead codes.
    pub fn usage(&self, indices: &[usize]) -> CodeUsage {
        usage(indices, self.codes())
    }
}

pub fn usage(indices: &[usize], codes: usize) -> CodeUsage {
    let mut hist = vec![0usize; codes];
    for &i in indices {
        if i < codes {
            hist[i] += 1;
        }
    }
    let n = indices.len().max(1) as f64;
    let entropy: f64 = hist
        .iter()
        .filter(|&&c| c > 0)
        .map(|&c| {
            let p = c as f64 / n;
            -p * p.ln()
        })
        .sum();
    CodeUsage {
        perplexity: entropy.exp(),
        dead_share: hist.iter().filter(|&&c| c == 0).count() as f64 / codes as f64,
    }
}

/// Helper for tests and tools: a codebook from host values.
pub fn codebook_from(values: Vec<f32>, codes: usize, dim: usize, device: &Device) -> Quantizer {
    Quantizer {
        codebook: Param::from_tensor(Tensor::from_data(
            TensorData::new(values, [codes, dim]),
            device,
        )),
    }
}
