//! Nearest-code search on the host: for each `d`-wide row `z` the arg-min over codes `j` of
//! `‖c_j‖² − 2 z·c_j` (`‖z‖²` is the same for every code of a row, so it is left out), first
//! index on ties, NaN never winning.
//!
//! On x86-64 register-blocked kernels written here do the search: with AVX-512, twelve rows
//! against thirty-two codes at a time in twenty-four accumulators; with AVX2 and FMA, six rows
//! against sixteen codes in twelve. The codebook is packed once into panels so every step is
//! two aligned loads, the broadcasts and the FMAs, and the arg-min is taken from the
//! accumulators, so no products are ever stored. They are written by hand (not gemm) because
//! gemm writes the `(rows, K)` products and reads them back, and measured slower
//! (`benches/codebook_lookup.rs`). Elsewhere, blocks of 256 rows are one gemm call each with the
//! arg-min read while the block is still in cache.

use rayon::prelude::*;

/// A nearest-code search over `(z, codebook, d)`: the arg-min code of each row.
pub type Search = fn(&[f32], &[f32], usize) -> Vec<usize>;

/// The searches this CPU can run at [`formats::cpu::level`] (`VQFACE_CPU` may lower it), by
/// name, the one [`nearest_host`] uses first; all give the same answer (the kernels sum in the same order; gemm may differ in the last bit, so rows
/// whose two nearest codes are that close may go either way). Tests and benchmarks run each.
pub fn searches() -> Vec<(&'static str, Search)> {
    let mut all: Vec<(&'static str, Search)> = Vec::new();
    #[cfg(target_arch = "x86_64")]
    {
        use formats::cpu::{Level, level};
        if level() >= Level::Avx512 {
            all.push(("avx512", |z, c, d| search(z, c, d, avx512::nearest)));
        }
        if level() >= Level::Avx2 {
            all.push(("avx2", |z, c, d| search(z, c, d, avx2::nearest)));
        }
    }
    all.push(("gemm", nearest_gemm));
    all
}

/// Nearest code of each `d`-wide row of `z` among the rows of `codebook` (see the module
/// documentation), by the first of [`searches`] (chosen once per process: this runs on every
/// quantizer call). Rows run in parallel.
pub fn nearest_host(z: &[f32], codebook: &[f32], d: usize) -> Vec<usize> {
    static BEST: std::sync::OnceLock<Search> = std::sync::OnceLock::new();
    (BEST.get_or_init(|| searches()[0].1))(z, codebook, d)
}

/// The same search by gemm calls on every CPU (the last of [`searches`]).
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
        match formats::cpu::level() {
            // SAFETY: `level` never exceeds what the CPU has: AVX-512F, AVX2 and FMA here.
            formats::cpu::Level::Avx512 => return unsafe { v4(row, add) },
            // SAFETY: as above: AVX2 and FMA.
            formats::cpu::Level::Avx2 => return unsafe { v3(row, add) },
            formats::cpu::Level::Portable => {}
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

/// What the register-blocked kernels share: the packed codebook and the parallel loop.
#[cfg(target_arch = "x86_64")]
mod simd {
    use rayon::prelude::*;

    /// Rows a parallel task (a multiple of both kernels' tile heights).
    const BLOCK: usize = 192;

    /// The codebook in panels of two vectors of codes (`2 · lanes(V)` codes), `p`-major
    /// within a panel (`(panel, p, lane)`), padded with zero codes whose `‖c‖²` is +∞ so they
    /// never win; aligned as `V` is.
    pub(super) struct Packed<V> {
        pub data: Vec<V>,
        pub cc: Vec<f32>,
        pub panels: usize,
    }

    /// Packs `codebook` (`k` rows of `d`) for vectors `V` of `f32` lanes (`__m256`, `__m512`).
    pub(super) fn pack<V: Copy>(codebook: &[f32], cc: &[f32], d: usize) -> Packed<V> {
        let nr = 2 * std::mem::size_of::<V>() / 4;
        let k = cc.len();
        let panels = k.div_ceil(nr);
        // SAFETY: `V` is a vector of f32 lanes, for which all-zero bits are a valid value.
        let mut data = vec![unsafe { std::mem::zeroed::<V>() }; panels * d * 2];
        // SAFETY: `data` holds panels · d · 2 vectors of nr / 2 floats, contiguous, and every
        // write below stays within (panel < panels, p < d, lane < nr).
        let flat = unsafe {
            std::slice::from_raw_parts_mut(data.as_mut_ptr() as *mut f32, panels * d * nr)
        };
        for j in 0..k {
            let (panel, lane) = (j / nr, j % nr);
            for p in 0..d {
                flat[(panel * d + p) * nr + lane] = codebook[j * d + p];
            }
        }
        let mut padded = cc.to_vec();
        padded.resize(panels * nr, f32::INFINITY);
        Packed {
            data,
            cc: padded,
            panels,
        }
    }

    /// Runs `tile` (`mr` rows of `z` to their arg-mins) over every row, blocks in parallel;
    /// a block's last, short tile is run on a zero-padded copy and its extra rows dropped.
    pub(super) fn rows(
        z: &[f32],
        d: usize,
        mr: usize,
        tile: impl Fn(&[f32], &mut [usize]) + Sync,
    ) -> Vec<usize> {
        let mut out = vec![0usize; z.len() / d];
        out.par_chunks_mut(BLOCK)
            .enumerate()
            .for_each(|(bi, codes)| {
                let zb = &z[bi * BLOCK * d..][..codes.len() * d];
                let full = codes.len() / mr * mr;
                for (zt, ot) in zb.chunks_exact(mr * d).zip(codes.chunks_exact_mut(mr)) {
                    tile(zt, ot);
                }
                if full < codes.len() {
                    let left = codes.len() - full;
                    let mut zt = vec![0.0f32; mr * d];
                    zt[..left * d].copy_from_slice(&zb[full * d..]);
                    let mut ot = vec![0usize; mr];
                    tile(&zt, &mut ot);
                    codes[full..].copy_from_slice(&ot[..left]);
                }
            });
        out
    }
}

/// The register-blocked search (see the module documentation) over the vector primitives of
/// the module it expands in: `V` (a vector of [`LANES`] floats), [`MR`] rows a tile and
/// `keep_min`, with `zero`, `splat` and `fma` made here from the ISA's intrinsics (all
/// `#[target_feature]` functions). One template, so the AVX2 and AVX-512 kernels sum in the
/// same order and cannot drift.
#[cfg(target_arch = "x86_64")]
macro_rules! register_blocked_search {
    ($feature:literal, $setzero:ident, $set1:ident, $fmadd:ident) => {
        use super::simd::{Packed, pack, rows};

        #[target_feature(enable = $feature)]
        #[inline]
        fn zero() -> V {
            $setzero()
        }

        #[target_feature(enable = $feature)]
        #[inline]
        fn splat(x: f32) -> V {
            $set1(x)
        }

        #[target_feature(enable = $feature)]
        #[inline]
        fn fma(a: V, b: V, c: V) -> V {
            $fmadd(a, b, c)
        }

        /// Codes a panel (two vectors).
        const NR: usize = 2 * LANES;

        pub(super) fn nearest(z: &[f32], codebook: &[f32], cc: &[f32], d: usize) -> Vec<usize> {
            let packed = pack::<V>(codebook, cc, d);
            // SAFETY: this module is only entered when the CPU has its features (checked by
            // the caller, `searches`); `rows` hands `tile` MR rows of z and MR outputs.
            rows(z, d, MR, |zt, ot| unsafe {
                tile(zt, &packed, d, cc.len(), ot)
            })
        }

        /// [`MR`] rows of `z` (`MR · d` values) against every panel; their arg-mins into `out`.
        #[target_feature(enable = $feature)]
        unsafe fn tile(z: &[f32], packed: &Packed<V>, d: usize, k: usize, out: &mut [usize]) {
            assert!(z.len() >= MR * d && out.len() >= MR);
            let mut best = [[f32::INFINITY; NR]; MR];
            let mut idx = [[0u32; NR]; MR];
            let zp = z.as_ptr();
            for panel in 0..packed.panels {
                let mut acc = [[zero(); 2]; MR];
                let base = packed.data[panel * d * 2..(panel + 1) * d * 2].as_ptr();
                for p in 0..d {
                    // SAFETY: `base` covers d · 2 vectors of this panel; `zp` covers MR · d
                    // floats.
                    let (b0, b1) = unsafe { (*base.add(2 * p), *base.add(2 * p + 1)) };
                    for (i, acc) in acc.iter_mut().enumerate() {
                        // SAFETY: as above.
                        let a = splat(unsafe { *zp.add(i * d + p) });
                        acc[0] = fma(a, b0, acc[0]);
                        acc[1] = fma(a, b1, acc[1]);
                    }
                }
                // Distances cc − 2·z·c, and a per-lane running minimum (strict: the earlier
                // panel keeps a tie, so the first index wins in the end).
                let cc = &packed.cc[panel * NR..(panel + 1) * NR];
                for i in 0..MR {
                    for h in 0..2 {
                        let at = LANES * h;
                        // SAFETY: `cc`, `best[i]` and `idx[i]` have NR lanes, `at + LANES`
                        // of them exist.
                        unsafe {
                            keep_min(
                                acc[i][h],
                                cc.as_ptr().add(at),
                                best[i].as_mut_ptr().add(at),
                                idx[i].as_mut_ptr().add(at),
                                (panel * NR + at) as i32,
                            )
                        };
                    }
                }
            }
            super::finish(&best, &idx, k, out);
        }
    };
}

/// Six rows against sixteen codes: 6 × 2 accumulators + 2 panel vectors + 1 broadcast = 15
/// of 16 registers.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    type V = __m256;
    const LANES: usize = 8;
    const MR: usize = 6;

    /// Lanes `best[l]` / `idx[l]` take `cc[l] − 2·acc[l]` and `first + l` where that is
    /// smaller (NaN never is).
    ///
    /// # Safety
    /// `cc`, `best` and `idx` point at [`LANES`] values each.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn keep_min(acc: V, cc: *const f32, best: *mut f32, idx: *mut u32, first: i32) {
        // SAFETY: the caller's pointers cover LANES values.
        unsafe {
            let v = _mm256_fmadd_ps(acc, _mm256_set1_ps(-2.0), _mm256_loadu_ps(cc));
            let old = _mm256_loadu_ps(best);
            let better = _mm256_cmp_ps::<_CMP_LT_OQ>(v, old);
            _mm256_storeu_ps(best, _mm256_blendv_ps(old, v, better));
            let j = _mm256_add_epi32(
                _mm256_set1_epi32(first),
                _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
            );
            let oi = _mm256_castsi256_ps(_mm256_loadu_si256(idx as *const __m256i));
            let ni = _mm256_blendv_ps(oi, _mm256_castsi256_ps(j), better);
            _mm256_storeu_si256(idx as *mut __m256i, _mm256_castps_si256(ni));
        }
    }

    register_blocked_search!(
        "avx2,fma",
        _mm256_setzero_ps,
        _mm256_set1_ps,
        _mm256_fmadd_ps
    );
}

/// Twelve rows against thirty-two codes: 12 × 2 accumulators + 2 panel vectors + 1 broadcast
/// = 27 of 32 registers.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    type V = __m512;
    const LANES: usize = 16;
    const MR: usize = 12;

    /// As the AVX2 `keep_min`, with a compare mask for the blends.
    ///
    /// # Safety
    /// `cc`, `best` and `idx` point at [`LANES`] values each.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn keep_min(acc: V, cc: *const f32, best: *mut f32, idx: *mut u32, first: i32) {
        // SAFETY: the caller's pointers cover LANES values.
        unsafe {
            let v = _mm512_fmadd_ps(acc, _mm512_set1_ps(-2.0), _mm512_loadu_ps(cc));
            let old = _mm512_loadu_ps(best);
            let better = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(v, old);
            _mm512_storeu_ps(best, _mm512_mask_blend_ps(better, old, v));
            let lanes = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
            let j = _mm512_add_epi32(_mm512_set1_epi32(first), lanes);
            let oi = _mm512_loadu_epi32(idx as *const i32);
            _mm512_storeu_epi32(idx as *mut i32, _mm512_mask_blend_epi32(better, oi, j));
        }
    }

    register_blocked_search!(
        "avx512f",
        _mm512_setzero_ps,
        _mm512_set1_ps,
        _mm512_fmadd_ps
    );
}

/// Each row's arg-min from its per-lane minima and their code indices (clamped to a real code
/// when every distance was NaN).
#[cfg(target_arch = "x86_64")]
fn finish<const L: usize>(best: &[[f32; L]], idx: &[[u32; L]], k: usize, out: &mut [usize]) {
    for ((b, i), o) in best.iter().zip(idx).zip(out) {
        let code = lanes_argmin(b, i, (f32::INFINITY, 0), |_| 0.0, 0..0);
        *o = code.min(k.saturating_sub(1));
    }
}
