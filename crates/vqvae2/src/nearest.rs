//! Nearest-code search on the host: for each `d`-wide row `z` the arg-min over codes `j` of
//! `‖c_j‖² − 2 z·c_j` (`‖z‖²` is the same for every code of a row, so it is left out), first
//! index on ties, NaN never winning.
//!
//! On x86-64 with AVX2 and FMA (and no AVX-512, where gemm's AVX-512 kernels are faster) a
//! register-blocked kernel written here does the search: six rows against sixteen codes at a
//! time in twelve accumulators, the codebook packed once into panels of sixteen codes so
//! every step is two aligned loads, six broadcasts and twelve FMAs, and the arg-min taken
//! from the accumulators, so no products are ever stored. It is written by hand (not gemm)
//! because gemm's AVX2 path writes the `(rows, K)` products and reads them back, and measured
//! slower (`benches/codebook_lookup.rs`). Elsewhere, blocks of 256 rows are one gemm call
//! each with the arg-min read while the block is still in cache.

use rayon::prelude::*;

/// Nearest code of each `d`-wide row of `z` among the rows of `codebook` (see the module
/// documentation). Rows run in parallel.
pub fn nearest_host(z: &[f32], codebook: &[f32], d: usize) -> Vec<usize> {
    #[cfg(target_arch = "x86_64")]
    if !std::is_x86_feature_detected!("avx512f")
        && std::is_x86_feature_detected!("avx2")
        && std::is_x86_feature_detected!("fma")
    {
        return search(z, codebook, d, avx2::nearest);
    }
    nearest_gemm(z, codebook, d)
}

/// The same search by gemm calls on every CPU (what [`nearest_host`] uses where the AVX2
/// kernel does not run); public so tests and benchmarks can compare the two.
pub fn nearest_gemm(z: &[f32], codebook: &[f32], d: usize) -> Vec<usize> {
    search(z, codebook, d, gemm_blocks)
}

/// A search over `(z, codebook, ‖c‖², d)`.
type Kernel = fn(&[f32], &[f32], &[f32], usize) -> Vec<usize>;

/// `kernel(z, codebook, ‖c‖², d)` after the empty cases.
fn search(z: &[f32], codebook: &[f32], d: usize, kernel: Kernel) -> Vec<usize> {
    let (n, k) = (z.len() / d.max(1), codebook.len() / d.max(1));
    if n == 0 || k == 0 {
        return vec![0; n];
    }
    let cc: Vec<f32> = codebook
        .chunks_exact(d)
        .map(|c| c.iter().map(|x| x * x).sum())
        .collect();
    kernel(z, codebook, &cc, d)
}

/// Blocks of 256 rows, each one gemm call into a products buffer, then the arg-min.
fn gemm_blocks(z: &[f32], codebook: &[f32], cc: &[f32], d: usize) -> Vec<usize> {
    // 256 rows a block: the codebook is packed once per block by gemm, so fewer, larger
    // blocks; each rayon task reuses one products buffer (no page faults per block).
    const BLOCK: usize = 256;
    let (n, k) = (z.len() / d, cc.len());
    let mut out = vec![0usize; n];
    out.par_chunks_mut(BLOCK).enumerate().for_each_init(
        || vec![0.0f32; BLOCK * k],
        |dst, (bi, codes)| {
            let rows = codes.len();
            let zb = &z[bi * BLOCK * d..][..rows * d];
            // SAFETY: `dst` holds at least rows × k (row-major: column stride 1, row stride
            // k), `zb` is rows × d (row-major), and the right side is the codebook read as
            // d × k (element (p, j) at j·d + p); every pointer covers its extent and nothing
            // aliases `dst`.
            unsafe {
                gemm::gemm(
                    rows,
                    k,
                    d,
                    dst.as_mut_ptr(),
                    1,
                    k as isize,
                    false,
                    zb.as_ptr(),
                    1,
                    d as isize,
                    codebook.as_ptr(),
                    d as isize,
                    1,
                    0.0,
                    -2.0,
                    false,
                    false,
                    false,
                    gemm::Parallelism::None,
                );
            }
            for (code, row) in codes.iter_mut().zip(dst.chunks_exact(k)) {
                *code = argmin_plus(row, cc);
            }
        },
    );
    out
}

/// `arg min_j (row[j] + add[j])`, first index on ties (NaN never wins), compiled for AVX-512 / AVX2 where
/// the CPU has them (chosen at run time; the answer is the same on every path).
fn argmin_plus(row: &[f32], add: &[f32]) -> usize {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx512f,avx2,fma")]
        unsafe fn v4(row: &[f32], add: &[f32]) -> usize {
            argmin_plus_body(row, add)
        }
        #[target_feature(enable = "avx2,fma")]
        unsafe fn v3(row: &[f32], add: &[f32]) -> usize {
            argmin_plus_body(row, add)
        }
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F, checked on the line above.
            return unsafe { v4(row, add) };
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA, checked on the line above.
            return unsafe { v3(row, add) };
        }
    }
    argmin_plus_body(row, add)
}

#[inline(always)]
fn argmin_plus_body(row: &[f32], add: &[f32]) -> usize {
    // Sixteen running minima side by side (compare and select per lane), then the lanes.
    const L: usize = 16;
    let k = row.len().min(add.len());
    let mut best = [f32::INFINITY; L];
    let mut idx = [0u32; L];
    let full = k / L * L;
    for base in (0..full).step_by(L) {
        for l in 0..L {
            let v = row[base + l] + add[base + l];
            let better = v < best[l];
            best[l] = if better { v } else { best[l] };
            idx[l] = if better { (base + l) as u32 } else { idx[l] };
        }
    }
    lanes_argmin(
        &best,
        &idx,
        (f32::INFINITY, 0),
        |j| row[j] + add[j],
        full..k,
    )
}

/// The arg-min over per-lane minima `best` at indices `idx` (smallest index on ties), then
/// over the `tail` indices scored by `score`, starting from `start`.
fn lanes_argmin(
    best: &[f32],
    idx: &[u32],
    start: (f32, usize),
    score: impl Fn(usize) -> f32,
    tail: std::ops::Range<usize>,
) -> usize {
    let (mut bv, mut bi) = start;
    for (&v, &i) in best.iter().zip(idx) {
        if v < bv || (v == bv && (i as usize) < bi) {
            (bv, bi) = (v, i as usize);
        }
    }
    for j in tail {
        let v = score(j);
        if v < bv {
            (bv, bi) = (v, j);
        }
    }
    bi
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use rayon::prelude::*;

    /// Codes a panel (two 8-lane vectors).
    const NR: usize = 16;
    /// Rows a tile: 6 × 2 accumulators + 2 panel vectors + 1 broadcast = 15 of 16 registers.
    const MR: usize = 6;
    /// Rows a parallel task.
    const BLOCK: usize = 192;

    /// The codebook in panels of [`NR`] codes, `p`-major within a panel (`(panel, p, lane)`),
    /// padded with zero codes whose `‖c‖²` is +∞ so they never win; 32-byte aligned.
    struct Packed {
        data: Vec<__m256>,
        cc: Vec<f32>,
        panels: usize,
    }

    fn pack(codebook: &[f32], cc: &[f32], d: usize) -> Packed {
        let k = cc.len();
        let panels = k.div_ceil(NR);
        // SAFETY: an all-zero bit pattern is a valid __m256.
        let mut data = vec![unsafe { std::mem::zeroed::<__m256>() }; panels * d * 2];
        // SAFETY: `data` holds panels · d · 2 vectors of 8 floats, contiguous, and every
        // write below stays within (panel < panels, p < d, lane < 16).
        let flat = unsafe {
            std::slice::from_raw_parts_mut(data.as_mut_ptr() as *mut f32, panels * d * NR)
        };
        for j in 0..k {
            let (panel, lane) = (j / NR, j % NR);
            for p in 0..d {
                flat[(panel * d + p) * NR + lane] = codebook[j * d + p];
            }
        }
        let mut padded = cc.to_vec();
        padded.resize(panels * NR, f32::INFINITY);
        Packed {
            data,
            cc: padded,
            panels,
        }
    }

    pub(super) fn nearest(z: &[f32], codebook: &[f32], cc: &[f32], d: usize) -> Vec<usize> {
        let n = z.len() / d;
        let packed = pack(codebook, cc, d);
        let k = cc.len();
        let mut out = vec![0usize; n];
        out.par_chunks_mut(BLOCK)
            .enumerate()
            .for_each(|(bi, codes)| {
                let zb = &z[bi * BLOCK * d..][..codes.len() * d];
                // SAFETY: this module is only entered when the CPU has AVX2 and FMA
                // (checked by the caller).
                unsafe { block(zb, &packed, d, k, codes) };
            });
        out
    }

    #[target_feature(enable = "avx2,fma")]
    unsafe fn block(z: &[f32], packed: &Packed, d: usize, k: usize, out: &mut [usize]) {
        let rows = out.len();
        let mut r = 0;
        while r + MR <= rows {
            // SAFETY: the caller's CPU has AVX2 and FMA; rows r..r+MR exist in `z`.
            unsafe { tile::<MR>(&z[r * d..(r + MR) * d], packed, d, k, &mut out[r..r + MR]) };
            r += MR;
        }
        let left = rows - r;
        let (zt, ot) = (&z[r * d..], &mut out[r..]);
        // SAFETY: as above, with the `left` remaining rows.
        unsafe {
            match left {
                1 => tile::<1>(zt, packed, d, k, ot),
                2 => tile::<2>(zt, packed, d, k, ot),
                3 => tile::<3>(zt, packed, d, k, ot),
                4 => tile::<4>(zt, packed, d, k, ot),
                5 => tile::<5>(zt, packed, d, k, ot),
                _ => {}
            }
        }
    }

    /// `R` rows of `z` (`R · d` values) against every panel; their arg-mins into `out`.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn tile<const R: usize>(
        z: &[f32],
        packed: &Packed,
        d: usize,
        k: usize,
        out: &mut [usize],
    ) {
        assert!(z.len() >= R * d && out.len() >= R);
        let mut best = [[f32::INFINITY; NR]; R];
        let mut idx = [[0u32; NR]; R];
        let zp = z.as_ptr();
        let lane_ids = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        for panel in 0..packed.panels {
            let mut acc = [[_mm256_setzero_ps(); 2]; R];
            let base = packed.data[panel * d * 2..(panel + 1) * d * 2].as_ptr();
            for p in 0..d {
                // SAFETY: `base` covers d · 2 vectors of this panel; `zp` covers R · d floats.
                unsafe {
                    let b0 = *base.add(2 * p);
                    let b1 = *base.add(2 * p + 1);
                    for i in 0..R {
                        let a = _mm256_broadcast_ss(&*zp.add(i * d + p));
                        acc[i][0] = _mm256_fmadd_ps(a, b0, acc[i][0]);
                        acc[i][1] = _mm256_fmadd_ps(a, b1, acc[i][1]);
                    }
                }
            }
            // Distances cc − 2·z·c, and a per-lane running minimum (strict: the earlier
            // panel keeps a tie, so the first index wins in the end).
            let cc = &packed.cc[panel * NR..(panel + 1) * NR];
            let first = _mm256_set1_epi32((panel * NR) as i32);
            for i in 0..R {
                for h in 0..2 {
                    // SAFETY: `cc` has 16 floats; `best[i]` and `idx[i]` have 16 lanes.
                    unsafe {
                        let c = _mm256_loadu_ps(cc.as_ptr().add(8 * h));
                        let v = _mm256_fmadd_ps(acc[i][h], _mm256_set1_ps(-2.0), c);
                        let bp = best[i].as_mut_ptr().add(8 * h);
                        let ip = idx[i].as_mut_ptr().add(8 * h) as *mut __m256i;
                        let old = _mm256_loadu_ps(bp);
                        let better = _mm256_cmp_ps::<_CMP_LT_OQ>(v, old);
                        _mm256_storeu_ps(bp, _mm256_blendv_ps(old, v, better));
                        let j = _mm256_add_epi32(
                            _mm256_add_epi32(first, _mm256_set1_epi32((8 * h) as i32)),
                            lane_ids,
                        );
                        let oi = _mm256_loadu_si256(ip);
                        let ni = _mm256_castps_si256(_mm256_blendv_ps(
                            _mm256_castsi256_ps(oi),
                            _mm256_castsi256_ps(j),
                            better,
                        ));
                        _mm256_storeu_si256(ip, ni);
                    }
                }
            }
        }
        for i in 0..R {
            let code = super::lanes_argmin(&best[i], &idx[i], (f32::INFINITY, 0), |_| 0.0, 0..0);
            out[i] = code.min(k.saturating_sub(1));
        }
    }
}
