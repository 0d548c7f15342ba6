//! Fused multi-head self-attention on the host CPU: forward and backward, key-padding mask and
//! dropout inside the kernel, laid out for small head widths.
//!
//! The paper's decoder has 32 heads of width 8: as tensor ops, `Q Kᵀ` and `A V` become
//! matmuls with an inner dimension of 8, which the flex backend runs at a few GFLOP/s, and in
//! training burn stores the `(B, H, T, T)` scores, softmax and a Bernoulli dropout mask drawn
//! element by element (a fifth of the `quick` training step went to drawing that mask). Here
//! each (item, head) pair is one task, taken a query row at a time, so no `T × T` matrix
//! exists: keys and values are stored dimension-major, so both products are contiguous dot
//! products over time, which vectorise; padded keys are skipped (weight exactly 0, as burn's
//! `−1e4` fill gives in f32). The forward keeps each row's log-sum-exp; the backward
//! recomputes the probabilities from it (FlashAttention's recipe) and **regenerates** the
//! dropout mask from a counter-based RNG (Philox 4×32-10 keyed by the call's seed, counter =
//! (key block, query, item·head)), so no mask is ever stored.
//!
//! [`crate::fused`] plugs these kernels into burn's autodiff as one operation.

use rayon::prelude::*;

/// `[B, T, H, dk]`: the layout of `q`, `k`, `v` and the context, `(B, T, H·dk)` row-major.
pub type Dims = [usize; 4];

/// Attention dropout: each weight is kept with probability `1 − p` and scaled by `1/(1 − p)`;
/// the mask is a pure function of `seed` and the position (see [`keep_scale`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dropout {
    pub p: f32,
    pub seed: u64,
}

impl Dropout {
    /// No dropout (inference).
    pub const NONE: Dropout = Dropout { p: 0.0, seed: 0 };
}

/// One Philox 4×32 block with 10 rounds (Salmon et al., SC'11; Random123's `philox4x32_10`).
pub fn philox4x32_10(mut ctr: [u32; 4], key: [u32; 2]) -> [u32; 4] {
    const M0: u64 = 0xD251_1F53;
    const M1: u64 = 0xCD9E_8D57;
    const W0: u32 = 0x9E37_79B9;
    const W1: u32 = 0xBB67_AE85;
    let mut k = key;
    for round in 0..10 {
        if round > 0 {
            k = [k[0].wrapping_add(W0), k[1].wrapping_add(W1)];
        }
        let p0 = M0 * ctr[0] as u64;
        let p1 = M1 * ctr[2] as u64;
        ctr = [
            (p1 >> 32) as u32 ^ ctr[1] ^ k[0],
            p1 as u32,
            (p0 >> 32) as u32 ^ ctr[3] ^ k[1],
            p0 as u32,
        ];
    }
    ctr
}

/// Philox blocks computed `LANES` at a time in structure-of-arrays form, so the rounds'
/// 32 × 32 → 64-bit products vectorise (one `vpmuludq` per lane group).
const LANES: usize = 16;

#[inline(always)]
fn philox_lanes(ctr: &mut [[u32; LANES]; 4], key: [u32; 2]) {
    const M0: u64 = 0xD251_1F53;
    const M1: u64 = 0xCD9E_8D57;
    let mut k = key;
    for round in 0..10 {
        if round > 0 {
            k = [
                k[0].wrapping_add(0x9E37_79B9),
                k[1].wrapping_add(0xBB67_AE85),
            ];
        }
        let [c0, c1, c2, c3] = ctr;
        for l in 0..LANES {
            let p0 = M0 * c0[l] as u64;
            let p1 = M1 * c2[l] as u64;
            let n0 = (p1 >> 32) as u32 ^ c1[l] ^ k[0];
            let n2 = (p0 >> 32) as u32 ^ c3[l] ^ k[1];
            c1[l] = p1 as u32;
            c3[l] = p0 as u32;
            c0[l] = n0;
            c2[l] = n2;
        }
    }
}

/// The dropout factor of weights `(task, i, j)` for `j` in `0..n`, written to `out[..n]`:
/// `0` (dropped) or `1/(1 − p)` (kept). Philox block `j / 4` (counter `[j / 4, i, task, 0]`,
/// key = the seed's two halves) gives the uniforms of keys `j..j + 4`: the same values as
/// [`philox4x32_10`] one block at a time (tested).
#[inline(always)]
pub fn keep_scale(drop: Dropout, task: usize, i: usize, out: &mut [f32]) {
    let scale = 1.0 / (1.0 - drop.p);
    let key = [drop.seed as u32, (drop.seed >> 32) as u32];
    // `u = (x >> 8) / 2^24 >= p` in integers: 24-bit integers and the scaling by 2^24 are exact
    // in f32, so this is `x >> 8 >= ⌈p · 2^24⌉`, without a float conversion per weight.
    let threshold = (drop.p as f64 * 16_777_216.0).ceil() as u32;
    for (group, chunk) in out.chunks_mut(4 * LANES).enumerate() {
        let mut ctr = [[0u32; LANES]; 4];
        for l in 0..LANES {
            ctr[0][l] = (group * LANES + l) as u32;
        }
        ctr[1] = [i as u32; LANES];
        ctr[2] = [task as u32; LANES];
        philox_lanes(&mut ctr, key);
        for (l, block) in chunk.chunks_mut(4).enumerate() {
            for (w, o) in block.iter_mut().enumerate() {
                *o = if ctr[w][l] >> 8 >= threshold {
                    scale
                } else {
                    0.0
                };
            }
        }
    }
}

/// `e^x` for `x ≤ 0` (softmax arguments), branch-free so that it vectorises: Cody–Waite
/// range reduction and Cephes' degree-6 polynomial for `expf` (within 2 ulp of libm's over
/// `[−87, 0]`, tested; below −87 it returns ~1e-38 rather than 0). libm's scalar `expf`
/// was an eighth of a training step.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let x = x.clamp(-87.0, 88.0);
    let n = (x * LOG2E).round_ties_even();
    let r = (-n).mul_add(LN2_LO, (-n).mul_add(LN2_HI, x));
    // Horner's rule in fused multiply-adds (half the instructions of separate ones).
    let p = [8.333_452e-3, 4.166_579_6e-2, 1.666_666_5e-1, 0.5]
        .iter()
        .fold(1.987_569_1e-4 * r + 1.398_199_9e-3, |p, &c| p.mul_add(r, c));
    let e = (p * r).mul_add(r, r) + 1.0;
    // 2^n from n's bits: adding 1.5·2^23 puts the integer n (|n| ≤ 127 here) in the low
    // mantissa bits, so the exponent is built with integer adds and a shift, which vectorise
    // (`n as i32` saturates and went lane by lane through scalar conversions).
    let n_bits = (n + 12_582_912.0).to_bits().wrapping_sub(0x4B40_0000);
    e * f32::from_bits(n_bits.wrapping_add(127) << 23)
}

/// One (item, head) task's keys and values, dimension-major (`kt[c·n + j]`): the scores and
/// `dO·v` are then axpys over the keys, and the context and `dQ` dots over the keys with
/// [`LANES`] partial sums; the keys are the long axis (the head width is as small as 8).
struct Head {
    kt: Vec<f32>,
    vt: Vec<f32>,
    n: usize,
}

impl Head {
    #[inline(always)]
    fn gather(k: &[f32], v: &[f32], dims: Dims, task: usize, n: usize) -> Head {
        let [_, t, heads, dk] = dims;
        let (bi, h, d) = (task / heads, task % heads, heads * dk);
        let mut kt = vec![0.0f32; dk * n];
        let mut vt = vec![0.0f32; dk * n];
        for j in 0..n {
            let row = (bi * t + j) * d + h * dk;
            for c in 0..dk {
                kt[c * n + j] = k[row + c];
                vt[c * n + j] = v[row + c];
            }
        }
        Head { kt, vt, n }
    }

    /// `s[j] = scale · q · k_j` for the valid keys.
    #[inline(always)]
    fn scores(&self, q: &[f32], scale: f32, s: &mut [f32]) {
        s.fill(0.0);
        for (c, &qc) in q.iter().enumerate() {
            let qc = qc * scale;
            for (sj, &kj) in s.iter_mut().zip(&self.kt[c * self.n..(c + 1) * self.n]) {
                *sj = qc.mul_add(kj, *sj);
            }
        }
    }
}

fn valid_keys(lengths: &[usize], bi: usize, t: usize) -> usize {
    lengths.get(bi).copied().unwrap_or(t).clamp(1, t)
}

/// Writes per-task `(T, dk)` blocks into a `(B, T, H·dk)` buffer.
fn scatter(blocks: &[Vec<f32>], dims: Dims) -> Vec<f32> {
    let [b, t, heads, dk] = dims;
    let d = heads * dk;
    let mut x = vec![0.0f32; b * t * d];
    for (task, block) in blocks.iter().enumerate() {
        let (bi, h) = (task / heads, task % heads);
        for i in 0..t {
            x[(bi * t + i) * d + h * dk..][..dk].copy_from_slice(&block[i * dk..(i + 1) * dk]);
        }
    }
    x
}

/// What a task reads: the forward's inputs, and for the backward pass its outputs and `dO`.
struct Args<'a> {
    q: &'a [f32],
    k: &'a [f32],
    v: &'a [f32],
    out: &'a [f32],
    lse: &'a [f32],
    dout: &'a [f32],
    dims: Dims,
    lengths: &'a [usize],
    drop: Dropout,
}

/// Runs a task body compiled for the best vector unit this CPU has (AVX-512, else AVX2, else
/// the portable build's SSE2), chosen at run time: the default build stays portable and still
/// uses AVX-512 where it exists. The bodies are `#[inline(always)]`, so each wrapper gets its
/// own copy; they add and multiply in the same order, so every path gives the same bits. The
/// products are fused multiply-adds (`mul_add`: one rounding, and half the instructions of a
/// multiply and an add, which Rust never contracts by itself); the portable build computes
/// the same fused result through libm, slowly, on the rare x86-64 CPU without FMA.
macro_rules! tuned {
    ($body:ident, $args:expr, $task:expr) => {{
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx512f,avx2,fma")]
            unsafe fn v4(a: &Args, task: usize) -> _ret_type!($body) {
                $body(a, task)
            }
            #[target_feature(enable = "avx2,fma")]
            unsafe fn v3(a: &Args, task: usize) -> _ret_type!($body) {
                $body(a, task)
            }
            match formats::cpu::level() {
                // SAFETY: `level` never exceeds what the CPU has: AVX-512F, AVX2 and FMA here.
                formats::cpu::Level::Avx512 => unsafe { v4($args, $task) },
                // SAFETY: as above: AVX2 and FMA.
                formats::cpu::Level::Avx2 => unsafe { v3($args, $task) },
                formats::cpu::Level::Portable => $body($args, $task),
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            $body($args, $task)
        }
    }};
}

macro_rules! _ret_type {
    (forward_task) => { (Vec<f32>, Vec<f32>) };
    (backward_task) => { (Vec<f32>, Vec<f32>, Vec<f32>) };
}

/// Forward: `q, k, v` `(B, T, H·dk)`, `lengths[b]` valid keys of item `b`. Returns the context
/// `(B, T, H·dk)` (before the output projection) and each row's log-sum-exp `(B, H, T)` of
/// the scaled, masked scores (before dropout), which the backward pass needs.
pub fn forward(
    q: &[f32],
    k: &[f32],
    v: &[f32],
    dims: Dims,
    lengths: &[usize],
    drop: Dropout,
) -> (Vec<f32>, Vec<f32>) {
    let [b, _, heads, _] = dims;
    let args = Args {
        q,
        k,
        v,
        out: &[],
        lse: &[],
        dout: &[],
        dims,
        lengths,
        drop,
    };
    let per_task: Vec<(Vec<f32>, Vec<f32>)> = (0..b * heads)
        .into_par_iter()
        .map(|task| tuned!(forward_task, &args, task))
        .collect();
    let (outs, lses): (Vec<_>, Vec<_>) = per_task.into_iter().unzip();
    (scatter(&outs, dims), lses.concat())
}

/// Context only (inference, no dropout): what the frozen decoder and generation call.
pub fn attention(q: &[f32], k: &[f32], v: &[f32], dims: Dims, lengths: &[usize]) -> Vec<f32> {
    forward(q, k, v, dims, lengths, Dropout::NONE).0
}

/// What the backward pass needs of the forward: its inputs `q`, `k`, `v` and its outputs, the
/// context `out` and the log-sum-exp `lse`.
#[derive(Debug, Clone, Copy)]
pub struct Saved<'a> {
    pub q: &'a [f32],
    pub k: &'a [f32],
    pub v: &'a [f32],
    pub out: &'a [f32],
    pub lse: &'a [f32],
}

/// Gradients `(dq, dk, dv)`, each `(B, T, H·dk)`, of a loss whose gradient with respect to the
/// context is `dout`, given what the forward saved.
///
/// Per query row `i` (p = softmax row, m = dropout factors, D_i = dO_i · out_i):
/// `dV_j += p_ij m_ij dO_i`, `ds_ij = p_ij (m_ij dO_i·v_j − D_i)`, `dQ_i = scale Σ_j ds_ij k_j`,
/// `dK_j += scale ds_ij q_i`.
pub fn backward(
    saved: Saved<'_>,
    dout: &[f32],
    dims: Dims,
    lengths: &[usize],
    drop: Dropout,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let [b, _, heads, _] = dims;
    let Saved { q, k, v, out, lse } = saved;
    type Grads = (Vec<f32>, Vec<f32>, Vec<f32>);
    let args = Args {
        q,
        k,
        v,
        out,
        lse,
        dout,
        dims,
        lengths,
        drop,
    };
    let per_task: Vec<Grads> = (0..b * heads)
        .into_par_iter()
        .map(|task| tuned!(backward_task, &args, task))
        .collect();
    let mut dqs = Vec::with_capacity(per_task.len());
    let mut dks = Vec::with_capacity(per_task.len());
    let mut dvs = Vec::with_capacity(per_task.len());
    for (a, b, c) in per_task {
        dqs.push(a);
        dks.push(b);
        dvs.push(c);
    }
    (
        scatter(&dqs, dims),
        scatter(&dks, dims),
        scatter(&dvs, dims),
    )
}

/// Where every task body starts: its sizes, item, head, valid keys and gathered keys/values.
struct TaskStart {
    t: usize,
    dk: usize,
    d: usize,
    scale: f32,
    bi: usize,
    h: usize,
    n: usize,
    head: Head,
}

impl TaskStart {
    #[inline(always)]
    fn new(a: &Args, task: usize) -> Self {
        let [_, t, heads, dk] = a.dims;
        let (bi, h) = (task / heads, task % heads);
        let n = valid_keys(a.lengths, bi, t);
        TaskStart {
            t,
            dk,
            d: heads * dk,
            scale: 1.0 / (dk as f32).sqrt(),
            bi,
            h,
            n,
            head: Head::gather(a.k, a.v, a.dims, task, n),
        }
    }

    /// `(t, dk, d, scale, item, head index, valid keys, keys and values)`.
    #[inline(always)]
    #[allow(clippy::type_complexity)]
    fn into_parts(self) -> (usize, usize, usize, f32, usize, usize, usize, Head) {
        let s = self;
        (s.t, s.dk, s.d, s.scale, s.bi, s.h, s.n, s.head)
    }
}

/// One (item, head) task of [`forward`]: its `(T, dk)` context block and `(T,)` log-sum-exps.
///
/// `LANES` query rows at a time, one per vector lane: the scores of the block are kept
/// key-major (`st[j][l]`, 16 KB for 256 keys), so the row maxima, the exponentials, the row
/// sums and `P V` are all lane-wise, with no horizontal reduction (per row, the same
/// additions in the same order as one row at a time).
#[inline(always)]
fn forward_task(a: &Args, task: usize) -> (Vec<f32>, Vec<f32>) {
    let (t, dk, d, scale, bi, h, n, head) = TaskStart::new(a, task).into_parts();
    let (q, drop) = (a.q, a.drop);
    let mut out = vec![0.0f32; t * dk];
    let mut lse = vec![0.0f32; t];
    let mut st = vec![[0.0f32; LANES]; n];
    let mut qb = vec![[0.0f32; LANES]; dk];
    let mut keep = vec![0.0f32; n];
    for i0 in (0..t).step_by(LANES) {
        let rows = (t - i0).min(LANES);
        for (l, i) in (i0..i0 + rows).enumerate() {
            let qi = &q[(bi * t + i) * d + h * dk..][..dk];
            for (c, &x) in qi.iter().enumerate() {
                qb[c][l] = x * scale;
            }
        }
        for qc in qb.iter_mut() {
            qc[rows..].fill(0.0);
        }
        block_scores(&mut st, &qb, &head.kt, n);
        let mut m = [f32::NEG_INFINITY; LANES];
        for sj in &st {
            for l in 0..LANES {
                m[l] = m[l].max(sj[l]);
            }
        }
        let mut total = [0.0f32; LANES];
        for sj in st.iter_mut() {
            for l in 0..LANES {
                sj[l] = exp(sj[l] - m[l]);
                total[l] += sj[l];
            }
        }
        for l in 0..rows {
            lse[i0 + l] = m[l] + total[l].ln();
        }
        if drop.p > 0.0 {
            for l in 0..rows {
                keep_scale(drop, task, i0 + l, &mut keep);
                for (sj, &kj) in st.iter_mut().zip(&keep) {
                    sj[l] *= kj;
                }
            }
        }
        block_context(&mut out[i0 * dk..], rows, dk, &st, &head.vt, &total);
    }
    (out, lse)
}

/// The scores of a block of query rows against every key, `st[j][l] = Σ_c qb[c][l] k_jc`
/// (`kt`: the keys transposed, `dk × n`): four keys at a time, so four independent chains
/// of adds hide the add latency (each score's sum still runs over c in order).
#[inline(always)]
fn block_scores(st: &mut [[f32; LANES]], qb: &[[f32; LANES]], kt: &[f32], n: usize) {
    let mut quads = st.chunks_exact_mut(4);
    for (j4, s4) in (&mut quads).enumerate() {
        let j = 4 * j4;
        let mut acc = [[0.0f32; LANES]; 4];
        for (c, qc) in qb.iter().enumerate() {
            let kc = &kt[c * n + j..c * n + j + 4];
            for (a, &k) in acc.iter_mut().zip(kc) {
                for l in 0..LANES {
                    a[l] = qc[l].mul_add(k, a[l]);
                }
            }
        }
        s4.copy_from_slice(&acc);
    }
    let done = n / 4 * 4;
    for (j, sj) in quads.into_remainder().iter_mut().enumerate() {
        let mut acc = [0.0f32; LANES];
        for (c, qc) in qb.iter().enumerate() {
            let kc = kt[c * n + done + j];
            for l in 0..LANES {
                acc[l] = qc[l].mul_add(kc, acc[l]);
            }
        }
        *sj = acc;
    }
}

/// The context of a block's `rows` query rows, `out[l·dk + c] = Σ_j p_lj v_jc / total_l`
/// (`vt`: the values transposed, `dk × n`): eight dimensions at a time over the keys (eight
/// independent chains of adds; each sum still runs over j in order), the rest one by one.
#[inline(always)]
fn block_context(
    out: &mut [f32],
    rows: usize,
    dk: usize,
    st: &[[f32; LANES]],
    vt: &[f32],
    total: &[f32; LANES],
) {
    let n = st.len();
    let mut c = 0;
    while c < dk {
        let w = if dk - c >= 8 { 8 } else { 1 };
        let mut acc = [[0.0f32; LANES]; 8];
        if w == 8 {
            let vc: [&[f32]; 8] = std::array::from_fn(|u| &vt[(c + u) * n..][..n]);
            // Every slice `n` long, so the indexing below needs no checks in the loop.
            let st = &st[..n];
            for (j, sj) in st.iter().enumerate() {
                for (a, vu) in acc.iter_mut().zip(&vc) {
                    let v = vu[j];
                    for l in 0..LANES {
                        a[l] = sj[l].mul_add(v, a[l]);
                    }
                }
            }
        } else {
            for (sj, &v) in st.iter().zip(&vt[c * n..(c + 1) * n]) {
                for l in 0..LANES {
                    acc[0][l] = sj[l].mul_add(v, acc[0][l]);
                }
            }
        }
        for (u, a) in acc[..w].iter().enumerate() {
            for l in 0..rows {
                out[l * dk + c + u] = a[l] * (1.0 / total[l]);
            }
        }
        c += w;
    }
}

/// One (item, head) task of [`backward`]: its `(T, dk)` blocks of dQ, dK, dV.
#[inline(always)]
fn backward_task(a: &Args, task: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let (out, lse, dout) = (a.out, a.lse, a.dout);
    let (t, dk, d, scale, bi, h, n, head) = TaskStart::new(a, task).into_parts();
    let (q, drop) = (a.q, a.drop);
    let mut dq = vec![0.0f32; t * dk];
    let mut dkt = vec![0.0f32; dk * n];
    let mut dvt = vec![0.0f32; dk * n];
    let (mut p, mut keep, mut dp) = (vec![0.0f32; n], vec![1.0f32; n], vec![0.0f32; n]);
    let mut dst = vec![[0.0f32; LANES]; n];
    for i in 0..t {
        let row = (bi * t + i) * d + h * dk;
        let (qi, doi, oi) = (&q[row..][..dk], &dout[row..][..dk], &out[row..][..dk]);
        head.scores(qi, scale, &mut p);
        let l = lse[task * t + i];
        for pj in p.iter_mut() {
            *pj = exp(*pj - l);
        }
        if drop.p > 0.0 {
            keep_scale(drop, task, i, &mut keep);
        }
        // dp_j = m_j · dO_i·v_j; dV_j += p_j m_j dO_i.
        dp.fill(0.0);
        for (c, &g) in doi.iter().enumerate() {
            let vc = &head.vt[c * n..(c + 1) * n];
            for (x, &vj) in dp.iter_mut().zip(vc) {
                *x = g.mul_add(vj, *x);
            }
            for ((x, &pj), &mj) in dvt[c * n..(c + 1) * n].iter_mut().zip(&p).zip(&keep) {
                *x += pj * mj * g;
            }
        }
        let di: f32 = doi.iter().zip(oi).map(|(a, b)| a * b).sum();
        // ds_j = p_j (m_j dp_j − D_i), scaled once here.
        for ((x, &pj), &mj) in dp.iter_mut().zip(&p).zip(&keep) {
            *x = scale * pj * (mj * *x - di);
        }
        // dQ_i = Σ_j ds_j k_j, for `LANES` rows at once (lane = row), as the forward's `P V`.
        let l = i % LANES;
        for (d, &x) in dst.iter_mut().zip(&dp) {
            d[l] = x;
        }
        if l == LANES - 1 || i + 1 == t {
            let i0 = i - l;
            for c in 0..dk {
                let mut acc = [0.0f32; LANES];
                for (dj, &kv) in dst.iter().zip(&head.kt[c * n..(c + 1) * n]) {
                    for (a, &x) in acc.iter_mut().zip(dj) {
                        *a = x.mul_add(kv, *a);
                    }
                }
                for (r, a) in acc[..=l].iter().enumerate() {
                    dq[(i0 + r) * dk + c] = *a;
                }
            }
        }
        for c in 0..dk {
            let qc = qi[c];
            for (x, &s) in dkt[c * n..(c + 1) * n].iter_mut().zip(&dp) {
                *x = s.mul_add(qc, *x);
            }
        }
    }
    // Back to time-major (T, dk) blocks; padded keys get no gradient.
    let mut dkb = vec![0.0f32; t * dk];
    let mut dvb = vec![0.0f32; t * dk];
    for j in 0..n {
        for c in 0..dk {
            dkb[j * dk + c] = dkt[c * n + j];
            dvb[j * dk + c] = dvt[c * n + j];
        }
    }
    (dq, dkb, dvb)
}
