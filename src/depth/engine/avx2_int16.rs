//! The AVX2 kernel of the integer product ([`super::int16`]): `vpmaddwd`
//! multiplies 16 i16 pairs (two `k` steps of 8 columns) into 8 i32 sums,
//! `vpaddd` adds them to the accumulators — 16 multiply-adds per instruction
//! pair against the 8 of an f32 FMA.
//!
//! Register blocks (16 ymm): 32-column panels 3 rows × 4 vectors, 16-column
//! panels 6 rows × 2 vectors (12 accumulators either way); each row's `A`
//! pair broadcast with `vpbroadcastd`. Sums are exact (see the bound in
//! [`super::int16`]), so the result is the portable kernel's bit for bit:
//! `(acc as f32)·s_a·s_w`, then [`super::gemm::store_rows`].
//!
//! Invariant (as every kernel, see [`super::gemm`]): `C[i, j]` depends on row
//! `i` of `A` (and its scale) and column `j` of `W` only.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

use super::gemm::{Epilogue, MR, NR, Out, panel_width, store_rows};
use super::int16::{QRows, QWeights};

/// See the module docs.
///
/// # Safety
/// AVX2 must be available; the buffers were checked by [`super::int16::gemm`]
/// (`acc` holds `MR·NR` values).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub unsafe fn blocked(a: QRows, w: &QWeights, mut out: Out, ep: &Epilogue, acc: &mut [f32]) {
    assert!(acc.len() >= MR * NR);
    let n = w.n;
    let mut i0 = 0;
    while i0 < a.m {
        let rows = MR.min(a.m - i0);
        let (mut j0, mut off) = (0, 0);
        while j0 < n {
            let width = panel_width(n - j0);
            let panel = w.panel(off, width);
            let sw = w.scales(j0, width);
            let step = if width == NR { 3 } else { 6 };
            let mut r0 = 0;
            while r0 < rows {
                let r = step.min(rows - r0);
                let mut sa = [0.0f32; 6];
                for (q, s) in sa.iter_mut().enumerate().take(r) {
                    *s = a.row_scale(i0 + r0 + q);
                }
                // Row `i0 + r0 + q`'s values start here; `int16::gemm` checked
                // that every tap's `2·seg_pairs` values of every row lie in `a.data`.
                let base = (i0 + r0) * a.lda;
                let dst = &mut acc[r0 * NR..(r0 + r) * NR];
                // SAFETY: AVX2 runs here (this function's contract); the
                // pointers stay inside `a.data`, `panel`, `sw` and `dst`.
                unsafe {
                    match (r, width) {
                        (3, NR) => group::<3, 4>(&a, base, w.seg_pairs, panel, &sa, sw, dst),
                        (2, NR) => group::<2, 4>(&a, base, w.seg_pairs, panel, &sa, sw, dst),
                        (1, NR) => group::<1, 4>(&a, base, w.seg_pairs, panel, &sa, sw, dst),
                        (6, _) => group::<6, 2>(&a, base, w.seg_pairs, panel, &sa, sw, dst),
                        (5, _) => group::<5, 2>(&a, base, w.seg_pairs, panel, &sa, sw, dst),
                        (4, _) => group::<4, 2>(&a, base, w.seg_pairs, panel, &sa, sw, dst),
                        (3, _) => group::<3, 2>(&a, base, w.seg_pairs, panel, &sa, sw, dst),
                        (2, _) => group::<2, 2>(&a, base, w.seg_pairs, panel, &sa, sw, dst),
                        _ => group::<1, 2>(&a, base, w.seg_pairs, panel, &sa, sw, dst),
                    }
                }
                r0 += r;
            }
            store_rows(i0, rows, width.min(n - j0), acc, NR, &mut out, j0, ep);
            off += w.pairs * 2 * width;
            j0 += width;
        }
        i0 += rows;
    }
}

/// `R` rows × `8·V` columns:
/// `acc[q·NR + j] = (Σ_t Σ_p a₂(base + q·lda + taps[t] + 2p)·panel[t·pairs + p][j] as f32)·sa[q]·sw[j]`,
/// `a₂` a pair of i16 and the product `vpmaddwd`'s two-term dot product.
///
/// # Safety
/// AVX2; every row `base + q·lda` (q < R) holds each tap's `2·pairs` values;
/// `panel` holds `taps·pairs·16V` values, `sw` `8V`, `acc` `R·NR`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
#[allow(clippy::too_many_arguments)]
unsafe fn group<const R: usize, const V: usize>(a: &QRows, base: usize, pairs: usize, panel: &[i16], sa: &[f32; 6], sw: &[f32], acc: &mut [f32]) {
    debug_assert!(panel.len() >= a.taps.len() * pairs * 16 * V && sw.len() >= 8 * V && acc.len() >= R * NR && R <= 6);
    let mut c = [[_mm256_setzero_si256(); V]; R];
    let ap = a.data.as_ptr();
    let mut bp = panel.as_ptr();
    for &tap in a.taps {
        // SAFETY: see the function's contract.
        let at = unsafe { ap.add(base + tap) };
        for e in 0..pairs {
            let mut av = [_mm256_setzero_si256(); R];
            for (q, x) in av.iter_mut().enumerate() {
                // SAFETY: two i16 of row q inside `a.data` (contract); unaligned read.
                *x = _mm256_set1_epi32(unsafe { at.add(q * a.lda + 2 * e).cast::<i32>().read_unaligned() });
            }
            for v in 0..V {
                // SAFETY: 16 i16 of this pair's panel row (contract).
                let bv = unsafe { _mm256_loadu_si256(bp.add(16 * v).cast()) };
                for q in 0..R {
                    c[q][v] = _mm256_add_epi32(c[q][v], _mm256_madd_epi16(av[q], bv));
                }
            }
            bp = unsafe { bp.add(16 * V) };
        }
    }
    for (q, row) in c.iter().enumerate() {
        let s = _mm256_set1_ps(sa[q]);
        for (v, x) in row.iter().enumerate() {
            // SAFETY: `sw` holds 8·V scales and `acc` R·NR values, 8·V ≤ NR.
            unsafe {
                let f = _mm256_mul_ps(_mm256_mul_ps(_mm256_cvtepi32_ps(*x), s), _mm256_loadu_ps(sw.as_ptr().add(8 * v)));
                _mm256_storeu_ps(acc.as_mut_ptr().add(q * NR + 8 * v), f);
            }
        }
    }
}

/// Not on x86-64: never called ([`super::isa::avx2_available`] is false).
///
/// # Safety
/// Never safe to call.
#[cfg(not(target_arch = "x86_64"))]
pub unsafe fn blocked(_a: QRows, _w: &QWeights, _out: Out, _ep: &Epilogue, _acc: &mut [f32]) {
    unreachable!("AVX2 kernels exist only on x86-64")
}
