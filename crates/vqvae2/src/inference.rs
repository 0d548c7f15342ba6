//! Inference of a post-LN transformer stack on the host (flex), one pass per stack: the
//! values stay in one buffer through every layer, each `Linear` is one gemm that starts from
//! its bias (`dst = b + x W`), the residual add is fused into the layer norm, and the buffers
//! are reused from layer to layer.
//!
//! Why by hand: burn runs each of those steps as its own operation with a fresh output tensor
//! (a bias broadcast, a residual add, a copy to and from the host for the attention kernel),
//! and flex leaves matmuls below 192³ multiply-adds to one thread, which is every matmul of
//! the top (T/16) and bottom (T/8) levels at B = 1. The values equal burn's layer to float
//! rounding (tested against [`crate::Transformer::forward_reference`]).

use burn::backend::Flex;
use burn::backend::flex::FlexTensor;
use burn::module::Param;
use burn::nn::transformer::{TransformerEncoder, TransformerEncoderLayer};
use burn::nn::{LayerNorm, Linear};
use burn::tensor::{Tensor, TensorData};
use rayon::prelude::*;

/// burn's `TransformerEncoderConfig::layer_norm_eps` default, which every stack here uses
/// (burn keeps a built `LayerNorm`'s epsilon private).
const LAYER_NORM_EPS: f32 = 1e-5;

/// Matmuls of at least this many multiply-adds run on every core (flex: 192³ ≈ 7.1 M). On
/// the 2-core Zen 4, 16 × 256 × 256 (1 M) was 1.5× slower on two threads than on one, and
/// 32 × 256 × 1024 (8 M) 1.7× faster.
const PARALLEL_MACS: usize = 1 << 22;

/// Rows per task of the row-wise passes (bias fill, residual + layer norm).
const ROWS_PER_TASK: usize = 32;

/// A float tensor on flex as a contiguous primitive (no copy when it is contiguous already);
/// `None` off flex or under autodiff.
fn flex<const D: usize>(t: Tensor<D>) -> Option<FlexTensor> {
    if t.is_autodiff() {
        return None;
    }
    let p = t.try_into_primitive::<Flex>().ok()?.to_contiguous();
    p.as_slice::<f32>()?;
    Some(p)
}

/// An optional parameter (a bias) on the host: `Some(None)` when absent, `None` off flex.
fn flex_param(p: Option<&Param<Tensor<1>>>) -> Option<Option<FlexTensor>> {
    match p {
        Some(p) => flex(p.val()).map(Some),
        None => Some(None),
    }
}

fn values(p: &FlexTensor) -> &[f32] {
    p.as_slice::<f32>().unwrap_or(&[])
}

/// A `Linear`'s weight `(d_in, d_out)` and bias on the host.
struct HostLinear {
    weight: FlexTensor,
    bias: Option<FlexTensor>,
    d_in: usize,
    d_out: usize,
}

impl HostLinear {
    fn of(l: &Linear) -> Option<Self> {
        let [d_in, d_out] = l.weight.val().dims();
        Some(Self {
            weight: flex(l.weight.val())?,
            bias: flex_param(l.bias.as_ref())?,
            d_in,
            d_out,
        })
    }

    /// `out (rows, d_out) = x (rows, d_in) · W + b`.
    fn forward(&self, x: &[f32], rows: usize, out: &mut Vec<f32>) {
        let (k, n) = (self.d_in, self.d_out);
        out.clear();
        out.resize(rows * n, 0.0);
        let read_dst = match &self.bias {
            Some(b) => {
                let b = values(b);
                for_rows(out, n, |row| row.copy_from_slice(b));
                true
            }
            None => false,
        };
        let w = values(&self.weight);
        let dst = SendPtr(out.as_mut_ptr());
        let macs = rows * n * k;
        let threads = rayon::current_num_threads();
        if macs < PARALLEL_MACS || threads == 1 {
            gemm_columns(
                dst,
                x,
                w,
                [rows, k, n],
                0..n,
                read_dst,
                gemm::Parallelism::None,
            );
        } else if n >= 512 * threads {
            // Wide outputs (the feed-forward's first matmul): one column range per thread
            // beat gemm's own split by 1.4× at 256 × 256 × 1024 on 2 cores.
            let per = (n / threads).div_ceil(16) * 16;
            (0..threads).into_par_iter().for_each(|i| {
                let cols = (i * per).min(n)..((i + 1) * per).min(n);
                // Each task writes only its own columns of `out`.
                gemm_columns(
                    dst,
                    x,
                    w,
                    [rows, k, n],
                    cols,
                    read_dst,
                    gemm::Parallelism::None,
                );
            });
        } else {
            gemm_columns(
                dst,
                x,
                w,
                [rows, k, n],
                0..n,
                read_dst,
                gemm::Parallelism::Rayon(0),
            );
        }
    }
}

/// A raw pointer that tasks writing disjoint parts of one buffer share.
#[derive(Clone, Copy)]
struct SendPtr(*mut f32);
// SAFETY: only used by tasks that write disjoint elements, while the buffer outlives them.
unsafe impl Send for SendPtr {}
unsafe impl Sync for SendPtr {}

impl SendPtr {
    fn get(self) -> *mut f32 {
        self.0
    }
}

/// `out[:, cols] = (read_dst ? out[:, cols] : 0) + x · w[:, cols]`, with `x (rows, k)`,
/// `w (k, n)` and `out (rows, n)` row-major; `out` is the start of a live `rows × n` buffer
/// that no one else reads or writes in these columns meanwhile (tasks split the columns).
fn gemm_columns(
    out: SendPtr,
    x: &[f32],
    w: &[f32],
    [rows, k, n]: [usize; 3],
    cols: std::ops::Range<usize>,
    read_dst: bool,
    parallelism: gemm::Parallelism,
) {
    if cols.is_empty() {
        return;
    }
    assert!(cols.end <= n && x.len() >= rows * k && w.len() >= k * n);
    // SAFETY: dst is the rows × cols block of the rows × n buffer `out` (row stride n), lhs
    // rows × k (row stride k), rhs the k × cols block of `w` (row stride n), each within its
    // slice (checked above and by the caller); `out` is not aliased by `x` or `w`.
    unsafe {
        gemm::gemm(
            rows,
            cols.len(),
            k,
            out.get().add(cols.start),
            1,
            n as isize,
            read_dst,
            x.as_ptr(),
            1,
            k as isize,
            w.as_ptr().add(cols.start),
            1,
            n as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// `f` on each row of `x` (rows of `width`), [`ROWS_PER_TASK`] rows a task.
fn for_rows(x: &mut [f32], width: usize, f: impl Fn(&mut [f32]) + Sync) {
    x.par_chunks_mut(ROWS_PER_TASK * width)
        .for_each(|chunk| chunk.chunks_exact_mut(width).for_each(&f));
}

/// A layer norm's scale and shift on the host.
struct HostNorm {
    gamma: FlexTensor,
    beta: Option<FlexTensor>,
}

impl HostNorm {
    fn of(n: &LayerNorm) -> Option<Self> {
        Some(Self {
            gamma: flex(n.gamma.val())?,
            beta: flex_param(n.beta.as_ref())?,
        })
    }

    /// `x = LayerNorm(x + r)` row by row (mean, then the biased variance about it).
    fn add_norm(&self, x: &mut [f32], r: &[f32], width: usize) {
        let (g, b) = (values(&self.gamma), self.beta.as_ref().map(values));
        x.par_chunks_mut(ROWS_PER_TASK * width)
            .zip(r.par_chunks(ROWS_PER_TASK * width))
            .for_each(|(xc, rc)| {
                for (row, res) in xc.chunks_exact_mut(width).zip(rc.chunks_exact(width)) {
                    let mut sum = 0.0f32;
                    for (v, &a) in row.iter_mut().zip(res) {
                        *v += a;
                        sum += *v;
                    }
                    let mean = sum / width as f32;
                    let var =
                        row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / width as f32;
                    let inv = 1.0 / (var + LAYER_NORM_EPS).sqrt();
                    match b {
                        Some(b) => {
                            for ((v, &gi), &bi) in row.iter_mut().zip(g).zip(b) {
                                *v = (*v - mean) * inv * gi + bi;
                            }
                        }
                        None => {
                            for (v, &gi) in row.iter_mut().zip(g) {
                                *v = (*v - mean) * inv * gi;
                            }
                        }
                    }
                }
            });
    }
}

/// One post-LN encoder layer's weights on the host.
struct HostLayer {
    query: HostLinear,
    key: HostLinear,
    value: HostLinear,
    output: HostLinear,
    inner: HostLinear,
    outer: HostLinear,
    norm_1: HostNorm,
    norm_2: HostNorm,
    heads: usize,
}

impl HostLayer {
    fn of(l: &TransformerEncoderLayer) -> Option<Self> {
        let relu = matches!(l.pwff.activation, burn::nn::activation::Activation::Relu(_));
        if l.norm_first || !relu {
            return None;
        }
        Some(Self {
            query: HostLinear::of(&l.mha.query)?,
            key: HostLinear::of(&l.mha.key)?,
            value: HostLinear::of(&l.mha.value)?,
            output: HostLinear::of(&l.mha.output)?,
            inner: HostLinear::of(&l.pwff.linear_inner)?,
            outer: HostLinear::of(&l.pwff.linear_outer)?,
            norm_1: HostNorm::of(&l.norm_1)?,
            norm_2: HostNorm::of(&l.norm_2)?,
            heads: l.mha.n_heads,
        })
    }
}

/// Scratch buffers, reused by every layer of a stack.
#[derive(Default)]
struct Scratch {
    q: Vec<f32>,
    k: Vec<f32>,
    v: Vec<f32>,
    r: Vec<f32>,
    ff: Vec<f32>,
}

/// The stack's layers without dropout, `x = norm_1(x + MHA(x)); x = norm_2(x + FFN(x))`
/// with ReLU in the feed-forward, over `x (B, T, d)` whose item `b` has `lengths[b]` valid
/// keys. `None` when a tensor is not on flex (or is tracked by autodiff), or a layer is
/// pre-LN: the caller then uses burn's layer.
pub fn post_ln_stack(
    encoder: &TransformerEncoder,
    x: Tensor<3>,
    lengths: &[usize],
) -> Option<Tensor<3>> {
    let [b, t, d] = x.dims();
    let layers: Vec<HostLayer> = encoder
        .layers
        .iter()
        .map(HostLayer::of)
        .collect::<Option<_>>()?;
    if layers
        .iter()
        .any(|l| l.heads == 0 || d % l.heads != 0 || l.query.d_in != d || l.outer.d_out != d)
    {
        return None;
    }
    let mut h = values(&flex(x)?).to_vec();
    let rows = b * t;
    let mut s = Scratch::default();
    for l in &layers {
        l.query.forward(&h, rows, &mut s.q);
        l.key.forward(&h, rows, &mut s.k);
        l.value.forward(&h, rows, &mut s.v);
        let ctx =
            crate::attention::attention(&s.q, &s.k, &s.v, [b, t, l.heads, d / l.heads], lengths);
        l.output.forward(&ctx, rows, &mut s.r);
        l.norm_1.add_norm(&mut h, &s.r, d);
        l.inner.forward(&h, rows, &mut s.ff);
        for_rows(&mut s.ff, l.inner.d_out, |row| {
            for v in row {
                // Not `max`, which would turn a NaN into 0.
                if *v < 0.0 {
                    *v = 0.0;
                }
            }
        });
        l.outer.forward(&s.ff, rows, &mut s.r);
        l.norm_2.add_norm(&mut h, &s.r, d);
    }
    let out = FlexTensor::from_data(TensorData::new(h, [b, t, d]));
    Some(Tensor::from_primitive::<Flex>(out))
}
