//! Self-attention for inference on the host CPU, laid out for small head widths.
//!
//! The paper's decoder has 32 heads of width 8: as tensor ops, `Q Kᵀ` and `A V` become
//! matmuls with an inner dimension of 8, which the flex backend runs at a few GFLOP/s. Here
//! each (item, head) pair is one task: keys and values are stored dimension-major so both
//! products are contiguous dot products over time, which vectorise; padded keys are skipped
//! (weight exactly 0, as burn's `−1e4` fill gives in f32). Training keeps burn's differentiable
//! attention; this path is only taken when no gradient can be needed.

use rayon::prelude::*;

/// `q, k, v`: `(B, T, H·dk)` row-major with `dims = [B, T, H, dk]`; `lengths[b]` valid keys
/// of item `b`. Returns the context `(B, T, H·dk)` (before the output projection).
pub fn attention(q: &[f32], k: &[f32], v: &[f32], dims: [usize; 4], lengths: &[usize]) -> Vec<f32> {
    let [b, t, heads, dk] = dims;
    let d = heads * dk;
    let scale = 1.0 / (dk as f32).sqrt();
    let per_task: Vec<Vec<f32>> = (0..b * heads)
        .into_par_iter()
        .map(|task| {
            let (bi, h) = (task / heads, task % heads);
            let n = lengths.get(bi).copied().unwrap_or(t).clamp(1, t);
            // Dimension-major keys and values of this head: kt[c][j], vt[c][j].
            let mut kt = vec![0.0f32; dk * n];
            let mut vt = vec![0.0f32; dk * n];
            for j in 0..n {
                let row = (bi * t + j) * d + h * dk;
                for c in 0..dk {
                    kt[c * n + j] = k[row + c];
                    vt[c * n + j] = v[row + c];
                }
            }
            let mut out = vec![0.0f32; t * dk];
            let mut s = vec![0.0f32; n];
            for i in 0..t {
                let qrow = &q[(bi * t + i) * d + h * dk..][..dk];
                s.fill(0.0);
                for (c, &qc) in qrow.iter().enumerate() {
                    let qc = qc * scale;
                    for (sj, &kj) in s.iter_mut().zip(&kt[c * n..(c + 1) * n]) {
                        *sj += qc * kj;
                    }
                }
                let m = s.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
                for sj in s.iter_mut() {
                    *sj = (*sj - m).exp();
                }
                let total: f32 = s.iter().sum();
                let inv = 1.0 / total;
                for c in 0..dk {
                    let dot: f32 = s
                        .iter()
                        .zip(&vt[c * n..(c + 1) * n])
                        .map(|(p, x)| p * x)
                        .sum();
                    out[i * dk + c] = dot * inv;
                }
            }
            out
        })
        .collect();
    let mut ctx = vec![0.0f32; b * t * d];
    for (task, out) in per_task.iter().enumerate() {
        let (bi, h) = (task / heads, task % heads);
        for i in 0..t {
            ctx[(bi * t + i) * d + h * dk..][..dk].copy_from_slice(&out[i * dk..(i + 1) * dk]);
        }
    }
    ctx
}
