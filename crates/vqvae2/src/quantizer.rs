//! Vector quantizer: nearest code by Euclidean distance, straight-through gradients, the
//! codebook/commitment loss, temperature sampling, and code-usage statistics.

use burn::module::{Module, Param};
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Device, Distribution, Int, Tensor, TensorData};
use rand::Rng;

/// A codebook of `K` codes of width `D`.
#[derive(Module, Debug)]
pub struct Quantizer {
    /// `(K, D)`, initialised uniform(−1/K, 1/K).
    pub codebook: Param<Tensor<2>>,
    /// The statistics of a codebook that learns by EMA (VQ-VAE-2) instead of by gradient
    /// (the reference).
    pub ema: Option<Ema>,
    /// The low-dimensional, l2-normalised lookup; absent in the reference (lookup in `d`
    /// dimensions on raw distances).
    pub projection: Option<Projection>,
}

/// Exponential-moving-average statistics: frames per code `(K,)` and the sum of the latents
/// assigned to each code `(K, D)`. Saved with the weights so a resumed run continues exactly;
/// never touched by the optimiser (no gradient reaches them).
#[derive(Module, Debug)]
pub struct Ema {
    pub count: Param<Tensor<1>>,
    pub sum: Param<Tensor<2>>,
}

/// Low-dimensional, l2-normalised lookup (Yu et al. 2022, ViT-VQGAN): latents are projected
/// `d → c` (`to_code`) and normalised, compared with normalised codes (so distances lie in
/// [0, 2] whatever the latents' scale), and the chosen code is projected back `c → d`
/// (`from_code`).
#[derive(Module, Debug)]
pub struct Projection {
    pub to_code: Linear,
    pub from_code: Linear,
}

/// What one EMA step did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EmaStep {
    /// Codes moved onto a latent of the batch because their share of frames fell below the
    /// restart threshold.
    pub restarted: usize,
}

/// What quantizing a batch gives.
#[derive(Debug, Clone)]
pub struct Quantized {
    /// `(B, T, D)` quantized latents with straight-through gradients to `z`.
    pub q: Tensor<3>,
    /// `(B, T)` code indices.
    pub indices: Tensor<2, Int>,
    /// `(B, T, c)` the latents as the codebook sees them (projected and normalised with the
    /// low-dimensional lookup, else `z` itself): what EMA updates and restarts use.
    pub z_code: Tensor<3>,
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

/// A `codes × dim` codebook drawn from U(−1/K, 1/K), K = `codes` (the VQ-VAE references'
/// `embedding.weight.data.uniform_(-1/K, 1/K)`; also the baselines').
pub fn uniform_codebook(codes: usize, dim: usize, device: &Device) -> Param<Tensor<2>> {
    let r = 1.0 / codes as f64;
    let u = Distribution::Uniform(-r, r);
    Param::from_tensor(Tensor::random([codes, dim], u, device))
}

impl Quantizer {
    pub fn new(codes: usize, dim: usize, device: &Device) -> Self {
        Self {
            codebook: uniform_codebook(codes, dim, device),
            ema: None,
            projection: None,
        }
    }

    /// Builds a quantizer of `codes` codes for `d`-wide latents: with `code_dim = Some(c)` the
    /// lookup is low-dimensional and l2-normalised; with `ema` the codebook learns by EMA.
    pub fn build(
        codes: usize,
        d: usize,
        code_dim: Option<usize>,
        ema: bool,
        device: &Device,
    ) -> Self {
        let width = code_dim.unwrap_or(d);
        let mut q = if ema {
            Self::new_ema(codes, width, device)
        } else {
            Self::new(codes, width, device)
        };
        if let Some(c) = code_dim {
            // Drawn in this order (to_code, then from_code) since the first layout.
            let to_code = LinearConfig::new(d, c).init(device);
            let from_code = LinearConfig::new(c, d).init(device);
            q.projection = Some(Projection { to_code, from_code });
        }
        q
    }

    /// Whether lookups are low-dimensional and l2-normalised.
    pub fn is_normalised(&self) -> bool {
        self.projection.is_some()
    }

    /// `d`-wide latents `(…, d)` → what the codebook compares, `(…, c)`.
    pub fn project<const D: usize>(&self, z: Tensor<D>) -> Tensor<D> {
        match &self.projection {
            Some(p) => l2_normalise(p.to_code.forward(z)),
            None => z,
        }
    }

    /// The codes as compared and looked up: `(K, c)`, normalised with the low-dimensional
    /// lookup.
    pub fn code_vectors(&self) -> Tensor<2> {
        if self.is_normalised() {
            l2_normalise(self.codebook.val())
        } else {
            self.codebook.val()
        }
    }

    /// A code-space vector `(…, c)` → the `d`-wide quantized latent.
    fn unproject<const D: usize>(&self, q: Tensor<D>) -> Tensor<D> {
        match &self.projection {
            Some(p) => p.from_code.forward(q),
            None => q,
        }
    }

    /// A codebook that learns by EMA: statistics start as one frame per code at its value.
    pub fn new_ema(codes: usize, dim: usize, device: &Device) -> Self {
        let mut q = Self::new(codes, dim, device);
        q.ema = Some(Ema {
            count: Param::from_tensor(Tensor::ones([codes], device)),
            sum: Param::from_tensor(q.codebook.val().detach()),
        });
        q
    }

    /// Whether the codebook learns by EMA rather than by gradient.
    pub fn is_ema(&self) -> bool {
        self.ema.is_some()
    }

    pub fn codes(&self) -> usize {
        self.codebook.val().dims()[0]
    }

    /// Squared distances `‖z‖² − 2 z Cᵀ + ‖C‖²` of `d`-wide latents to the codes (after the
    /// projection, with the low-dimensional lookup): (N, d) → (N, K).
    pub fn squared_distances(&self, z: Tensor<2>) -> Tensor<2> {
        self.code_distances(self.project(z))
    }

    /// Squared distances of code-space rows: (N, c) → (N, K).
    pub fn code_distances(&self, z: Tensor<2>) -> Tensor<2> {
        let c = self.code_vectors();
        let zz = z.clone().square().sum_dim(1); // (N, 1)
        let cc = c.clone().square().sum_dim(1).reshape([1, self.codes()]); // (1, K)
        zz + cc - z.matmul(c.transpose()) * 2.0
    }

    /// Nearest code for each row: (N, D) → (N,).
    pub fn nearest(&self, z: Tensor<2>) -> Tensor<1, Int> {
        self.nearest_in_code_space(self.project(z))
    }

    /// Nearest code of code-space rows `(N, c)` → `(N,)`: on flex the fused host search
    /// ([`nearest_host`]), elsewhere the arg-min of [`Self::code_distances`].
    fn nearest_in_code_space(&self, zc: Tensor<2>) -> Tensor<1, Int> {
        let [n, c] = zc.dims();
        let device = zc.device();
        let book = self.code_vectors();
        let found = crate::fused::with_host_values(&book, |book| {
            crate::fused::with_host_values(&zc, |z| nearest_host(z, book, c))
        });
        if let Some(Some(codes)) = found {
            let codes: Vec<i64> = codes.into_iter().map(|x| x as i64).collect();
            return Tensor::from_data(TensorData::new(codes, [n]), &device);
        }
        self.code_distances(zc).argmin(1).reshape([n])
    }

    /// Codes `(N,)` → `d`-wide vectors `(N, d)`.
    pub fn lookup(&self, indices: Tensor<1, Int>) -> Tensor<2> {
        self.unproject(self.code_vectors().select(0, indices))
    }

    /// Quantizes `z (B, T, d)` with arg-min codes; `valid (B, T, 1)` masks the loss.
    pub fn forward(&self, z: Tensor<3>, valid: &Tensor<3>, beta: f64) -> Quantized {
        let [b, t, _] = z.dims();
        let zc = self.project(z.clone());
        let c = zc.dims()[2];
        let idx = self
            .nearest_in_code_space(zc.reshape([b * t, c]).detach())
            .reshape([b, t]);
        self.quantize_with(z, idx, valid, beta)
    }

    /// Quantizes with given codes (arg-min or sampled).
    pub fn quantize_with(
        &self,
        z: Tensor<3>,
        indices: Tensor<2, Int>,
        valid: &Tensor<3>,
        beta: f64,
    ) -> Quantized {
        let [b, t, _] = z.dims();
        let z = self.project(z);
        let d = z.dims()[2];
        let q = self
            .code_vectors()
            .select(0, indices.clone().reshape([b * t]))
            .reshape([b, t, d]);
        let count = valid.clone().sum().clamp_min(1.0) * d as f64;
        let commit =
            ((z.clone() - q.clone().detach()).square() * valid.clone()).sum() / count.clone();
        let loss = if self.is_ema() {
            // The codebook follows its EMA statistics, not a loss: only the commitment term.
            commit * beta
        } else {
            let codebook =
                ((z.clone().detach() - q.clone()).square() * valid.clone()).sum() / count;
            codebook + commit * beta
        };
        // Straight-through: the value of q, the gradient of z.
        let q = self.unproject(z.clone() + (q - z.clone()).detach());
        Quantized {
            q,
            indices,
            loss,
            z_code: z,
        }
    }

    /// The factor on plain distances before τ: 1 for the reference lookup; `√d` with the
    /// low-dimensional l2-normalised lookup, whose unit-sphere distances would otherwise be
    /// about `√d` times smaller than the reference's (its latents are LayerNorm outputs of
    /// norm ≈ √d), so that τ = 0.2 keeps the meaning it has in the reference.
    pub fn distance_scale(&self) -> f64 {
        match &self.projection {
            Some(p) => (p.to_code.weight.val().dims()[0] as f64).sqrt(),
            None => 1.0,
        }
    }

    /// Samples codes from `softmax(−s·‖z − c‖ / τ)` (plain, not squared, distances, as
    /// `torch.cdist` gives them; `s` is [`Quantizer::distance_scale`]): (N, D) → (N,)
    /// indices, drawn on the host from `rng`.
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
        let scale = self.distance_scale();
        for (r, row) in d2.chunks_exact(k).enumerate() {
            let rng = &mut rngs[r / per_item.max(1)];
            let logits: Vec<f64> = row
                .iter()
                .map(|&x| -scale * (x.max(0.0) as f64).sqrt() / tau)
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
        let mut values = Self::host(self.codebook.val());
        let mut stats = self
            .ema
            .as_ref()
            .map(|e| (Self::host(e.count.val()), Self::host(e.sum.val())));
        let mean = stats
            .as_ref()
            .map(|(c, _)| c.iter().sum::<f32>() / k as f32)
            .unwrap_or(1.0);
        let mut moved = 0;
        for (code, &c) in counts.iter().enumerate() {
            if c == 0 {
                let row = rng.gen_range(0..n);
                let src = &candidates[row * d..(row + 1) * d];
                values[code * d..(code + 1) * d].copy_from_slice(src);
                if let Some((count, sum)) = stats.as_mut() {
                    count[code] = mean;
                    for (a, b) in sum[code * d..(code + 1) * d].iter_mut().zip(src) {
                        *a = b * mean;
                    }
                }
                moved += 1;
            }
        }
        if moved > 0 {
            self.set_values(values, stats);
        }
        moved
    }

    /// Host copy of a tensor's values.
    fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .expect("f32 tensor")
    }

    /// Replaces the codebook's values (and the EMA statistics, if given), keeping the
    /// parameters' ids so checkpoints and optimiser state stay attached.
    fn set_values(&mut self, values: Vec<f32>, stats: Option<(Vec<f32>, Vec<f32>)>) {
        let k = self.codes();
        let [_, d] = self.codebook.val().dims();
        self.codebook = put(&self.codebook, values, [k, d]);
        if let (Some((count, sum)), Some(e)) = (stats, &self.ema) {
            self.ema = Some(Ema {
                count: put(&e.count, count, [k]),
                sum: put(&e.sum, sum, [k, d]),
            });
        }
    }

    /// One EMA codebook step (van den Oord et al. 2017, appendix; VQ-VAE-2): with the batch's
    /// latents `rows (N × D)` and their codes, `count ← γ·count + (1−γ)·n_k`,
    /// `sum ← γ·sum + (1−γ)·Σ z`, code = sum / Laplace-smoothed count. A code whose count
    /// falls below `restart_share` × the mean count is dead: it moves onto a random row of the
    /// batch with the mean count, so every code stays in play. No-op without EMA statistics.
    pub fn ema_update(
        &mut self,
        rows: &[f32],
        codes: &[usize],
        decay: f64,
        restart_share: f64,
        rng: &mut impl Rng,
    ) -> EmaStep {
        let Some(Ema {
            count: count_p,
            sum: sum_p,
        }) = &self.ema
        else {
            return EmaStep::default();
        };
        let k = self.codes();
        let [_, d] = self.codebook.val().dims();
        let n = codes.len().min(rows.len() / d.max(1));
        if n == 0 {
            return EmaStep::default();
        }
        let mut count = Self::host(count_p.val());
        let mut sum = Self::host(sum_p.val());
        let g = decay as f32;
        let mut n_k = vec![0f32; k];
        let mut s_k = vec![0f32; k * d];
        for (i, &c) in codes.iter().take(n).enumerate() {
            if c < k {
                n_k[c] += 1.0;
                for (a, b) in s_k[c * d..(c + 1) * d]
                    .iter_mut()
                    .zip(&rows[i * d..(i + 1) * d])
                {
                    *a += b;
                }
            }
        }
        for j in 0..k {
            count[j] = g * count[j] + (1.0 - g) * n_k[j];
        }
        for (a, b) in sum.iter_mut().zip(&s_k) {
            *a = g * *a + (1.0 - g) * b;
        }
        let total: f32 = count.iter().sum();
        let mean = total / k as f32;
        let mut restarted = 0;
        for j in 0..k {
            if (count[j] as f64) < restart_share * mean as f64 {
                let r = rng.gen_range(0..n);
                count[j] = mean;
                for (a, b) in sum[j * d..(j + 1) * d]
                    .iter_mut()
                    .zip(&rows[r * d..(r + 1) * d])
                {
                    *a = b * mean;
                }
                restarted += 1;
            }
        }
        let total: f32 = count.iter().sum();
        let eps = 1e-5f32;
        let mut values = vec![0f32; k * d];
        for j in 0..k {
            let smoothed = (count[j] + eps) / (total + k as f32 * eps) * total;
            for (v, s) in values[j * d..(j + 1) * d]
                .iter_mut()
                .zip(&sum[j * d..(j + 1) * d])
            {
                *v = s / smoothed.max(1e-12);
            }
        }
        self.set_values(values, Some((count, sum)));
        EmaStep { restarted }
    }

    /// k-means initialisation from encoder outputs `rows (N × D)`: k-means++ seeding then
    /// `iters` Lloyd steps on the host; a cluster left empty takes a random row. With EMA
    /// statistics, each code starts with count `rows_per_step / K` (the scale the EMA
    /// counts settle at) at its centre. Returns the final mean squared distance of the rows
    /// to their centres (per dimension).
    pub fn kmeans_init(
        &mut self,
        rows: &[f32],
        rows_per_step: f64,
        iters: usize,
        rng: &mut impl Rng,
    ) -> f64 {
        let k = self.codes();
        let [_, d] = self.codebook.val().dims();
        let n = rows.len() / d.max(1);
        if n == 0 {
            return f64::NAN;
        }
        let (centres, err) = kmeans(rows, n, d, k, iters, rng);
        let per = (rows_per_step as f32 / k as f32).max(1e-3);
        let stats = self.is_ema().then(|| {
            (
                vec![per; k],
                centres.iter().map(|c| c * per).collect::<Vec<f32>>(),
            )
        });
        self.set_values(centres, stats);
        err
    }

    /// Codes of valid frames → perplexity and share of dead codes.
    pub fn usage(&self, indices: &[usize]) -> CodeUsage {
        usage(indices, self.codes())
    }
}

pub use crate::nearest::nearest_host;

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

/// k-means on `rows (n × d)`: k-means++ seeding, then `iters` Lloyd steps. Returns the
/// centres `(k × d)` and the mean squared distance per dimension.
pub fn kmeans(
    rows: &[f32],
    n: usize,
    d: usize,
    k: usize,
    iters: usize,
    rng: &mut impl Rng,
) -> (Vec<f32>, f64) {
    let dist =
        |a: &[f32], b: &[f32]| -> f32 { a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum() };
    let row = |i: usize| &rows[i * d..(i + 1) * d];
    let mut centres = Vec::with_capacity(k * d);
    centres.extend_from_slice(row(rng.gen_range(0..n)));
    let mut best: Vec<f32> = (0..n).map(|i| dist(row(i), &centres[0..d])).collect();
    while centres.len() < k * d {
        let total: f64 = best.iter().map(|&x| x as f64).sum();
        let pick = if total <= 0.0 {
            rng.gen_range(0..n)
        } else {
            let mut u = rng.r#gen::<f64>() * total;
            let mut p = n - 1;
            for (i, &b) in best.iter().enumerate() {
                if u < b as f64 {
                    p = i;
                    break;
                }
                u -= b as f64;
            }
            p
        };
        let c = centres.len() / d;
        centres.extend_from_slice(row(pick));
        for (i, b) in best.iter_mut().enumerate() {
            *b = b.min(dist(row(i), &centres[c * d..(c + 1) * d]));
        }
    }
    let mut assign = vec![0usize; n];
    let mut err = 0.0f64;
    for it in 0..=iters {
        err = 0.0;
        for (i, a) in assign.iter_mut().enumerate() {
            let (mut bj, mut bd) = (0, f32::INFINITY);
            for j in 0..k {
                let dd = dist(row(i), &centres[j * d..(j + 1) * d]);
                if dd < bd {
                    (bj, bd) = (j, dd);
                }
            }
            *a = bj;
            err += bd as f64;
        }
        if it == iters {
            break;
        }
        let mut sums = vec![0f32; k * d];
        let mut counts = vec![0usize; k];
        for (i, &a) in assign.iter().enumerate() {
            counts[a] += 1;
            for (s, x) in sums[a * d..(a + 1) * d].iter_mut().zip(row(i)) {
                *s += x;
            }
        }
        for j in 0..k {
            if counts[j] == 0 {
                let r = rng.gen_range(0..n);
                centres[j * d..(j + 1) * d].copy_from_slice(row(r));
            } else {
                for (c, s) in centres[j * d..(j + 1) * d]
                    .iter_mut()
                    .zip(&sums[j * d..(j + 1) * d])
                {
                    *c = s / counts[j] as f32;
                }
            }
        }
    }
    (centres, err / (n * d).max(1) as f64)
}

/// Helper for tests and tools: a codebook from host values.
pub fn codebook_from(values: Vec<f32>, codes: usize, dim: usize, device: &Device) -> Quantizer {
    Quantizer {
        codebook: Param::from_tensor(Tensor::from_data(
            TensorData::new(values, [codes, dim]),
            device,
        )),
        ema: None,
        projection: None,
    }
}

/// A parameter with new host values, keeping its id (checkpoints and optimiser state stay
/// attached) and whether it trains.
pub(crate) fn put<const D: usize>(
    p: &Param<Tensor<D>>,
    v: Vec<f32>,
    shape: [usize; D],
) -> Param<Tensor<D>> {
    p.clone().map(|old| {
        let t = Tensor::from_data(TensorData::new(v, shape), &old.device());
        t.set_require_grad(old.is_require_grad())
    })
}

/// Rows scaled to unit length along the last dimension.
pub fn l2_normalise<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    let n = x.clone().square().sum_dim(D - 1).add_scalar(1e-12).sqrt();
    x / n
}
