//! The vector quantiser of CodeTalker (§2.2) and ProbTalk3D (§4.2): one shared codebook
//! initialised U(−1/K, 1/K), nearest code by squared Euclidean distance, straight-through
//! gradient, loss `β·mean(‖sg(q)−z‖²) + mean(‖q−sg(z)‖²)` with β = 0.25 — and the two ways
//! the references cut a latent `(B, T, D)` into code rows ([`Layout`]).

use burn::module::{Module, Param};
use burn::tensor::{Device, Int, Tensor, TensorData};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// How a latent `(B, T, D)` is cut into rows of the code width.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Layout {
    /// Each frame's `D` values cut into consecutive chunks (CodeTalker's face components:
    /// 1024 = 16 × 64): `T·D/C` rows, frame by frame.
    FrameMajor,
    /// ProbTalk3D's fault 1 (§4.7), reproduced: the latent is transposed to `(D, T)` and the
    /// flat buffer cut into rows, so a row is C consecutive *time steps of one channel* (for
    /// T ≥ C) and rows depend on T and on where the wrap falls.
    ChannelMajor,
}

/// `(B, T, D)` → `(B·T·D/C, C)` rows in `layout`.
pub fn to_rows(z: Tensor<3>, layout: Layout, c: usize) -> Tensor<2> {
    let [b, t, d] = z.dims();
    let n = b * t * d / c;
    match layout {
        Layout::FrameMajor => z.reshape([n, c]),
        Layout::ChannelMajor => z.swap_dims(1, 2).reshape([n, c]),
    }
}

/// The inverse of [`to_rows`]: rows → `(B, T, D)`.
pub fn from_rows(rows: Tensor<2>, layout: Layout, [b, t, d]: [usize; 3]) -> Tensor<3> {
    match layout {
        Layout::FrameMajor => rows.reshape([b, t, d]),
        Layout::ChannelMajor => rows.reshape([b, d, t]).swap_dims(1, 2),
    }
}

/// Whether `(B, T, D)` latents can be cut into rows of `c` for every length `T`.
pub fn check_layout(layout: Layout, d: usize, c: usize) -> Result<(), String> {
    let ok = c > 0
        && match layout {
            Layout::FrameMajor => d.is_multiple_of(c),
            // Rows of C over a (D, T) buffer: D·T divisible by C for every T needs C | D.
            Layout::ChannelMajor => d.is_multiple_of(c),
        };
    if ok {
        Ok(())
    } else {
        Err(format!(
            "latent width {d} is not a multiple of code width {c}"
        ))
    }
}

#[derive(Module, Debug)]
pub struct Quantizer {
    /// `(K, C)`.
    pub embedding: Param<Tensor<2>>,
    #[module(skip)]
    pub layout: Layout,
}

/// What one quantisation gives.
pub struct Quantized {
    /// The quantised latent with the straight-through gradient, `(B, T, D)`.
    pub q: Tensor<3>,
    /// The chosen code of every row, `(rows,)`.
    pub codes: Tensor<1, Int>,
    /// `β·mean(‖sg(q)−z‖²) + mean(‖q−sg(z)‖²)`, β = 0.25.
    pub loss: Tensor<1>,
}

impl Quantizer {
    pub fn new(codes: usize, width: usize, layout: Layout, device: &Device) -> Self {
        Self {
            embedding: vqvae2::quantizer::uniform_codebook(codes, width, device),
            layout,
        }
    }

    pub fn width(&self) -> usize {
        self.embedding.dims()[1]
    }

    pub fn codes(&self) -> usize {
        self.embedding.dims()[0]
    }

    /// Squared Euclidean distance of every row to every code, `(rows, K)`.
    pub fn distances(&self, rows: Tensor<2>) -> Tensor<2> {
        let e = self.embedding.val();
        let zz = rows.clone().powi_scalar(2).sum_dim(1);
        let ee = e.clone().powi_scalar(2).sum_dim(1).transpose();
        zz + ee - rows.matmul(e.transpose()) * 2.0
    }

    fn finish(&self, z: Tensor<3>, codes: Tensor<1, Int>) -> Quantized {
        let dims = z.dims();
        let q = from_rows(
            self.embedding.val().select(0, codes.clone()),
            self.layout,
            dims,
        );
        let n = z.clone().dims().iter().product::<usize>() as f64;
        let commit = (q.clone().detach() - z.clone()).powi_scalar(2).sum() / n;
        let codebook = (q.clone() - z.clone().detach()).powi_scalar(2).sum() / n;
        Quantized {
            q: z.clone() + (q - z).detach(),
            codes,
            loss: commit * 0.25 + codebook,
        }
    }

    /// Nearest codes (arg-min of the squared distance). `z (B, T, D)`.
    pub fn quantize(&self, z: Tensor<3>) -> Quantized {
        let rows = to_rows(z.clone().detach(), self.layout, self.width());
        let codes = self.distances(rows).argmin(1).flatten::<1>(0, 1);
        self.finish(z, codes)
    }

    /// One code per row drawn from `softmax(−d²/τ)` over the **squared** distances (§4.4,
    /// §4.6: the reference's temperature, not the vqface model's plain distances).
    pub fn quantize_sampled(&self, z: Tensor<3>, tau: f64, rng: &mut impl Rng) -> Quantized {
        let rows = to_rows(z.clone().detach(), self.layout, self.width());
        let [n, k] = [rows.dims()[0], self.codes()];
        let d = vqvae2::host(self.distances(rows));
        let codes: Vec<i64> = (0..n)
            .map(|r| sample_row(&d[r * k..(r + 1) * k], tau, rng) as i64)
            .collect();
        let device = z.device();
        let codes = Tensor::<1, Int>::from_data(TensorData::new(codes, [n]), &device);
        self.finish(z, codes)
    }

    /// The latent of given codes (no gradient path to a latent), `dims = (B, T, D)`.
    pub fn lookup(&self, codes: Tensor<1, Int>, dims: [usize; 3]) -> Tensor<3> {
        from_rows(self.embedding.val().select(0, codes), self.layout, dims)
    }
}

/// One draw from `softmax(−d/τ)` over a row of squared distances (in f64, shifted by the
/// minimum so no weight underflows to a row of zeros).
pub fn sample_row(d: &[f32], tau: f64, rng: &mut impl Rng) -> usize {
    let min = d.iter().copied().fold(f32::INFINITY, f32::min) as f64;
    let w: Vec<f64> = d
        .iter()
        .map(|&x| (-(x as f64 - min) / tau.max(1e-12)).exp())
        .collect();
    let total: f64 = w.iter().sum();
    let mut u = rng.gen_range(0.0..total);
    for (i, x) in w.iter().enumerate() {
        if u < *x {
            return i;
        }
        u -= x;
    }
    w.len() - 1
}
