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
        // Every value is written below (the bias, or gemm without reading `out`): only a
        // buffer that grows needs filling (zeroing it on every call was 2 % of a forward).
        out.truncate(rows * n);
        out.resize(rows * n, 0.0);
        let read_dst = match &self.bias {
            Some(b) => {
                let b = values(b);
                for_rows(out, n, |row| row.copy_from_slice(b));
                true
            }
            None => false,
        };
        gemm_into(
            out,
            Lhs::rows(x, k),
            values(&self.weight),
            [rows, k, n],
            read_dst,
        );
    }
}

/// `dst (m, n) = [dst +] a (m, k) · b (k, n)`, row-major and contiguous. From
/// [`PARALLEL_MACS`] multiply-adds on, one column range a thread, each a single-threaded gemm:
/// at 256 × 256 × 1024 on the 2-core Zen 4 that took 0.79 ms against 1.09 ms with gemm's own
/// split (and 1.42 ms on one thread), and at B = 1 every matmul of the decoder is that size.
fn gemm_into(dst: &mut [f32], a: Lhs, b: &[f32], [m, k, n]: [usize; 3], accumulate: bool) {
    assert!(dst.len() >= m * n, "gemm_into: destination too short");
    let ptr = SendPtr(dst.as_mut_ptr());
    let threads = rayon::current_num_threads();
    if m * k * n < PARALLEL_MACS || threads == 1 || n < 32 * threads {
        gemm_columns(ptr, a, b, [m, k, n], 0..n, accumulate);
        return;
    }
    let per = n.div_ceil(threads).div_ceil(16) * 16;
    (0..threads).into_par_iter().for_each(|i| {
        let cols = (i * per).min(n)..((i + 1) * per).min(n);
        // Each task writes only its own columns of `dst`.
        gemm_columns(ptr, a, b, [m, k, n], cols, accumulate);
    });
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

/// A left-hand matrix `(m, k)`: element `(r, c)` at `data[offset + r·rs + c·cs]`.
#[derive(Clone, Copy)]
struct Lhs<'a> {
    data: &'a [f32],
    offset: usize,
    rs: usize,
    cs: usize,
}

impl<'a> Lhs<'a> {
    /// Row-major and contiguous, `k` wide.
    fn rows(data: &'a [f32], k: usize) -> Self {
        Self {
            data,
            offset: 0,
            rs: k,
            cs: 1,
        }
    }
}

/// `out[:, cols] = (read_dst ? out[:, cols] : 0) + a · w[:, cols]`, with `a (rows, k)` as
/// [`Lhs`] says, `w (k, n)` and `out (rows, n)` row-major; `out` is the start of a live
/// `rows × n` buffer that no one else reads or writes in these columns meanwhile (tasks split
/// the columns).
fn gemm_columns(
    out: SendPtr,
    a: Lhs,
    w: &[f32],
    [rows, k, n]: [usize; 3],
    cols: std::ops::Range<usize>,
    read_dst: bool,
) {
    if cols.is_empty() || rows == 0 || k == 0 {
        return;
    }
    let last = a.offset + (rows - 1) * a.rs + (k - 1) * a.cs;
    assert!(cols.end <= n && last < a.data.len() && w.len() >= k * n);
    // SAFETY: dst is the rows × cols block of the rows × n buffer `out` (row stride n), lhs
    // the strided rows × k matrix whose last element is within its slice, rhs the k × cols
    // block of `w` (row stride n), each within its slice (checked above and by the caller);
    // `out` is not aliased by `a` or `w`.
    unsafe {
        gemm::gemm(
            rows,
            cols.len(),
            k,
            out.get().add(cols.start),
            1,
            n as isize,
            read_dst,
            a.data.as_ptr().add(a.offset),
            a.cs as isize,
            a.rs as isize,
            w.as_ptr().add(cols.start),
            1,
            n as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// Row-wise passes over fewer values than this run on the calling thread: handing a pass
/// of 256 × 256 values to the pool cost more than the pass (perf of the B = 1 forward: 14 %
/// of its samples in waking, yielding and joining rayon's threads).
const PARALLEL_VALUES: usize = 1 << 17;

/// `f` on each row of `x` (rows of `width`), [`ROWS_PER_TASK`] rows a task.
fn for_rows(x: &mut [f32], width: usize, f: impl Fn(&mut [f32]) + Sync) {
    if x.len() < PARALLEL_VALUES {
        x.chunks_exact_mut(width).for_each(f);
        return;
    }
    x.par_chunks_mut(ROWS_PER_TASK * width)
        .for_each(|chunk| chunk.chunks_exact_mut(width).for_each(&f));
}

/// `f` on each pair of `rows`-row chunks of `x` and `y`, on the pool from
/// [`PARALLEL_VALUES`] values of `x` on.
fn for_chunk_pairs(
    x: &mut [f32],
    y: &[f32],
    (x_chunk, y_chunk): (usize, usize),
    f: impl Fn(&mut [f32], &[f32]) + Sync,
) {
    if x.len() < PARALLEL_VALUES {
        x.chunks_mut(x_chunk)
            .zip(y.chunks(y_chunk))
            .for_each(|(a, b)| f(a, b));
    } else {
        x.par_chunks_mut(x_chunk)
            .zip(y.par_chunks(y_chunk))
            .for_each(|(a, b)| f(a, b));
    }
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
        let chunk = ROWS_PER_TASK * width;
        for_chunk_pairs(x, r, (chunk, chunk), |xc, rc| {
            for (row, res) in xc.chunks_exact_mut(width).zip(rc.chunks_exact(width)) {
                let mut sum = 0.0f32;
                for (v, &a) in row.iter_mut().zip(res) {
                    *v += a;
                    sum += *v;
                }
                let mean = sum / width as f32;
                let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / width as f32;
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

// ------------------------------------------------------------------ conv blocks on the host
//
// The down and up blocks and the decoder's output convolution at inference, channel-major
// `(B, C, T)` as burn's blocks are. burn runs each block as about a dozen operations on small
// tensors (fill the padding, pad, convolve, three reductions of the instance norm, the
// activation, fill again, pool), each with a fresh output; at B = 1 that per-operation cost
// was most of the 22 ms the forward spent outside its transformers. Here each block is one
// gemm (three for the transposed convolution: one tap for the even frames, two for the odd)
// and two passes over its output. The
// values equal burn's blocks to float rounding (tested against `forward_reference`).

/// A `MaskedInstanceNorm`'s parameters on the host, each channel's `γ, β` side by side (one
/// chunk a channel for the row passes), read once per block.
struct HostInstanceNorm {
    gamma_beta: Vec<f32>,
    eps: f32,
    over: crate::blocks::NormOver,
}

impl HostInstanceNorm {
    fn of(n: &crate::blocks::MaskedInstanceNorm) -> Option<Self> {
        let (g, b) = (flex(n.gamma.val())?, flex(n.beta.val())?);
        Some(Self {
            gamma_beta: values(&g)
                .iter()
                .zip(values(&b))
                .flat_map(|(&g, &b)| [g, b])
                .collect(),
            eps: n.eps as f32,
            over: n.over,
        })
    }

    /// The norm followed by LeakyReLU(0.2), in place on one item's `(C, T)`: statistics over
    /// the first `len` frames, applied to all `T` (or, per frame, over its channels).
    fn forward_leaky(&self, x: &mut [f32], t: usize, len: usize) {
        if self.over == crate::blocks::NormOver::Frame {
            return self.forward_leaky_frames(x, t);
        }
        let eps = self.eps;
        for_chunk_pairs(x, &self.gamma_beta, (t, 2), |row, gb| {
            let valid = &row[..len];
            let mean = valid.iter().sum::<f32>() / len as f32;
            let var = valid.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / len as f32;
            let scale = gb[0] / (var + eps).sqrt();
            for v in row.iter_mut() {
                let y = (*v - mean) * scale + gb[1];
                // Not `max`/`min`, which would turn a NaN into a number.
                *v = if y < 0.0 { y * 0.2 } else { y };
            }
        });
    }

    /// [`crate::blocks::NormOver::Frame`]: each of the `T` frames of `(C, T)` over its
    /// channels, as burn's `mean_dim(1)` computes it (sums in channel order).
    fn forward_leaky_frames(&self, x: &mut [f32], t: usize) {
        let c = x.len() / t.max(1);
        let (mut mean, mut var) = (vec![0.0f32; t], vec![0.0f32; t]);
        for row in x.chunks_exact(t) {
            for (m, v) in mean.iter_mut().zip(row) {
                *m += v;
            }
        }
        mean.iter_mut().for_each(|m| *m /= c as f32);
        for row in x.chunks_exact(t) {
            for ((s, v), m) in var.iter_mut().zip(row).zip(&mean) {
                *s += (v - m) * (v - m);
            }
        }
        let inv: Vec<f32> = var
            .iter()
            .map(|v| 1.0 / (v / c as f32 + self.eps).sqrt())
            .collect();
        for (row, gb) in x.chunks_exact_mut(t).zip(self.gamma_beta.chunks_exact(2)) {
            for ((v, m), k) in row.iter_mut().zip(&mean).zip(&inv) {
                let y = (*v - m) * k * gb[0] + gb[1];
                *v = if y < 0.0 { y * 0.2 } else { y };
            }
        }
    }
}

/// A `Conv1d(k = 3)` on host values, with burn's other settings checked.
struct HostConv3 {
    /// `(C_out, C_in · 3)`, burn's layout read as a matrix.
    weight: FlexTensor,
    bias: Option<FlexTensor>,
    c_in: usize,
    c_out: usize,
}

impl HostConv3 {
    fn of(c: &burn::nn::conv::Conv1d) -> Option<Self> {
        let [c_out, c_in, k] = c.weight.val().dims();
        let valid = matches!(c.padding, burn::nn::PaddingConfig1d::Valid);
        if k != 3 || c.stride != 1 || c.dilation != 1 || c.groups != 1 || !valid {
            return None;
        }
        Some(Self {
            weight: flex(c.weight.val())?,
            bias: flex_param(c.bias.as_ref())?,
            c_in,
            c_out,
        })
    }

    /// `conv(replicate_pad(fill_padding(x)))` for one item `x (C_in, T)` with `len` valid
    /// frames: frame `j` of the padded input is `x[clamp(j − 1, 0, len − 1)]`. → `(C_out, T)`.
    fn forward(&self, x: &[f32], t: usize, len: usize, cols: &mut Vec<f32>, out: &mut [f32]) {
        // Every value is written below.
        cols.truncate(self.c_in * 3 * t);
        cols.resize(self.c_in * 3 * t, 0.0);
        for_chunk_pairs(cols, x, (3 * t, t), |c, xi| {
            for (k, row) in c.chunks_exact_mut(t).enumerate() {
                for (j, v) in row.iter_mut().enumerate() {
                    *v = xi[(j + k).saturating_sub(1).min(len - 1)];
                }
            }
        });
        let accumulate = self.bias.is_some();
        if let Some(b) = &self.bias {
            for (row, &bi) in out.chunks_exact_mut(t).zip(values(b)) {
                row.fill(bi);
            }
        }
        let w = values(&self.weight);
        gemm_into(
            out,
            Lhs::rows(w, self.c_in * 3),
            cols,
            [self.c_out, self.c_in * 3, t],
            accumulate,
        );
    }
}

/// The values of `x (B, C, T)` and its dims, or `None` off flex.
fn host_bct(x: Tensor<3>) -> Option<(Vec<f32>, [usize; 3])> {
    let dims = x.dims();
    Some((values(&flex(x)?).to_vec(), dims))
}

fn to_tensor(v: Vec<f32>, dims: [usize; 3]) -> Tensor<3> {
    Tensor::from_primitive::<Flex>(FlexTensor::from_data(TensorData::new(v, dims)))
}

/// Each item's valid length as the mask's tensors define it (at least 1, at most `t`).
fn lengths_at(mask: &crate::blocks::Mask, b: usize) -> Option<Vec<usize>> {
    (mask.lengths.len() == b).then(|| mask.lengths.iter().map(|&l| l.clamp(1, mask.t)).collect())
}

/// `DownBlock` at inference: `(B, C_in, T)` → `(B, C_out, T/2)`; `None` off flex, under
/// autodiff, or for settings other than the block's own (burn's ops then run).
pub fn down_block(
    block: &crate::blocks::DownBlock,
    x: Tensor<3>,
    mask: &crate::blocks::Mask,
) -> Option<Tensor<3>> {
    let pool = &block.pool;
    let pool_ok =
        pool.kernel_size == 2 && pool.stride == 2 && pool.dilation == 1 && !pool.ceil_mode;
    if !pool_ok || !matches!(pool.padding, burn::nn::PaddingConfig1d::Valid) {
        return None;
    }
    let conv = HostConv3::of(&block.conv)?;
    let norm = HostInstanceNorm::of(&block.norm)?;
    let (x, [b, c_in, t]) = host_bct(x)?;
    if c_in != conv.c_in || t != mask.t || t % 2 != 0 {
        return None;
    }
    let lengths = lengths_at(mask, b)?;
    let c_out = conv.c_out;
    let mut out = vec![0.0f32; b * c_out * (t / 2)];
    let (mut cols, mut y) = (Vec::new(), vec![0.0f32; c_out * t]);
    for (i, &len) in lengths.iter().enumerate() {
        conv.forward(
            &x[i * c_in * t..(i + 1) * c_in * t],
            t,
            len,
            &mut cols,
            &mut y,
        );
        norm.forward_leaky(&mut y, t, len);
        // `fill_padding` (frames from `len` on take frame `len − 1`), then MaxPool1d(2).
        let o = &mut out[i * c_out * (t / 2)..(i + 1) * c_out * (t / 2)];
        for_chunk_pairs(o, &y, (t / 2, t), |orow, yrow| {
            let at = |j: usize| yrow[j.min(len - 1)];
            for (p, v) in orow.iter_mut().enumerate() {
                *v = at(2 * p).max(at(2 * p + 1));
            }
        });
    }
    Some(to_tensor(out, [b, c_out, t / 2]))
}

/// `UpBlock` at inference: `(B, C_in, T)` at `mask_in` → `(B, C_out, 2T)` at `mask_out`;
/// `None` as for [`down_block`]. ConvTranspose1d(k = 3, stride 2, padding 1, output padding 1)
/// puts input frame `i` at output `2i − 1 + k`: even output `2m` is `W₁ᵀ x_m`, odd `2m + 1`
/// is `W₂ᵀ x_m + W₀ᵀ x_{m+1}` (plus the bias), with `W_k[c_in, c_out]` = weight `[.., .., k]`.
pub fn up_block(
    block: &crate::blocks::UpBlock,
    x: Tensor<3>,
    mask_in: &crate::blocks::Mask,
    mask_out: &crate::blocks::Mask,
) -> Option<Tensor<3>> {
    let c = &block.conv;
    let [c_in, c_out, k] = c.weight.val().dims();
    let settings = k == 3 && c.stride == 2 && c.padding == 1 && c.padding_out == 1;
    if !settings || c.dilation != 1 || c.groups != 1 {
        return None;
    }
    let weight = flex(c.weight.val())?;
    let bias = flex_param(c.bias.as_ref())?;
    let norm = HostInstanceNorm::of(&block.norm)?;
    let (x, [b, ci, t]) = host_bct(x)?;
    if ci != c_in || t != mask_in.t || mask_out.t != 2 * t {
        return None;
    }
    let (len_in, len_out) = (lengths_at(mask_in, b)?, lengths_at(mask_out, b)?);
    // `W_kᵀ (C_out, C_in)` read in place from burn's `[C_in, C_out, 3]` weight (strided, no
    // copy: transposing the three taps of every block on every call was 3 % of a forward).
    let w = values(&weight);
    let tap = |k: usize| Lhs {
        data: w,
        offset: k,
        rs: 3,
        cs: 3 * c_out,
    };
    let (t2, mut out) = (2 * t, vec![0.0f32; b * c_out * 2 * t]);
    let (mut xs, mut even, mut odd) = (
        vec![0.0f32; 2 * c_in * t],
        vec![0.0f32; c_out * t],
        vec![0.0f32; c_out * t],
    );
    for i in 0..b {
        let xi = &x[i * c_in * t..(i + 1) * c_in * t];
        let l = len_in[i];
        // Rows 0..C_in: x with its padding zeroed; rows C_in..2 C_in: the same shifted by one.
        let (now, next) = xs.split_at_mut(c_in * t);
        for ((a, s), row) in now
            .chunks_exact_mut(t)
            .zip(next.chunks_exact_mut(t))
            .zip(xi.chunks_exact(t))
        {
            a[..l].copy_from_slice(&row[..l]);
            a[l..].fill(0.0);
            s.fill(0.0);
            s[..l - 1].copy_from_slice(&row[1..l]);
        }
        let accumulate = bias.is_some();
        if let Some(bv) = &bias {
            for ((e, o), &bi) in even
                .chunks_exact_mut(t)
                .zip(odd.chunks_exact_mut(t))
                .zip(values(bv))
            {
                e.fill(bi);
                o.fill(bi);
            }
        }
        let (now, next) = xs.split_at(c_in * t);
        gemm_into(&mut even, tap(1), now, [c_out, c_in, t], accumulate);
        gemm_into(&mut odd, tap(2), now, [c_out, c_in, t], accumulate);
        gemm_into(&mut odd, tap(0), next, [c_out, c_in, t], true);
        let o = &mut out[i * c_out * t2..(i + 1) * c_out * t2];
        for ((row, e), od) in o
            .chunks_exact_mut(t2)
            .zip(even.chunks_exact(t))
            .zip(odd.chunks_exact(t))
        {
            for (m, pair) in row.chunks_exact_mut(2).enumerate() {
                pair[0] = e[m];
                pair[1] = od[m];
            }
        }
        norm.forward_leaky(o, t2, len_out[i]);
    }
    Some(to_tensor(out, [b, c_out, t2]))
}

/// The decoder's output `Conv1d(replicate_pad(fill_padding(h)))` at inference:
/// `(B, C_in, T)` → `(B, C_out, T)`; `None` as for [`down_block`].
pub fn output_conv(
    conv: &burn::nn::conv::Conv1d,
    h: Tensor<3>,
    mask: &crate::blocks::Mask,
) -> Option<Tensor<3>> {
    let conv = HostConv3::of(conv)?;
    let (x, [b, c_in, t]) = host_bct(h)?;
    if c_in != conv.c_in || t != mask.t {
        return None;
    }
    let lengths = lengths_at(mask, b)?;
    let c_out = conv.c_out;
    let mut out = vec![0.0f32; b * c_out * t];
    let mut cols = Vec::new();
    for (i, &len) in lengths.iter().enumerate() {
        let o = &mut out[i * c_out * t..(i + 1) * c_out * t];
        conv.forward(&x[i * c_in * t..(i + 1) * c_in * t], t, len, &mut cols, o);
    }
    Some(to_tensor(out, [b, c_out, t]))
}
