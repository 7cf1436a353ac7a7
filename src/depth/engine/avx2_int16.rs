//! The AVX2 kernel of the integer product ([`super::int16`]): `vpmaddwd`
//! multiplies 16 i16 pairs (two `k` steps of 8 columns) into 8 i32 sums,
//! `vpaddd` adds them to the accumulators — 16 multiply-adds per instruction
//! pair against the 8 of an f32 FMA.
//!
//! Register blocks (16 ymm): 6 rows × 2 vectors of 8 columns (12
//! accumulators; a 32-column panel is two such 16-column halves), each row's
//! `A` pair broadcast with `vpbroadcastd`. (3 rows × 4 vectors needs 17
//! registers — 12 sums, 3 broadcasts, a weight vector and the product — and
//! the compiler spills a sum to the stack in the inner loop.) Sums are exact (see the bound in
//! [`super::int16`]), so the result is the portable kernel's bit for bit:
//! `(acc as f32)·s_a·s_w`, then [`super::gemm::store_rows`].
//!
//! Invariant (as every kernel, see [`super::gemm`]): `C[i, j]` depends on row
//! `i` of `A` (and its scale) and column `j` of `W` only.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

use super::gemm::{Epilogue, MR, NR, Out, for_each_block};
use super::int16::{QRows, QWeights};

/// See the module docs: the blocks of [`super::gemm::for_each_block!`],
/// six rows by 16 columns at a time.
///
/// Invariant: exact i32 sums, dequantized as `(acc as f32)·s_a·s_w`, so the
/// result is the portable kernel's (`int16::blocked_portable`) bit for bit.
///
/// # Safety
/// AVX2 must be available; the buffers were checked by [`super::int16::gemm`]
/// (`acc` holds `MR·NR` values).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub unsafe fn blocked(a: QRows, w: &QWeights, mut out: Out, ep: &Epilogue, acc: &mut [f32]) {
    assert!(acc.len() >= MR * NR);
    // The macro writes the loops out here: the kernel compiles with this
    // function's target features.
    for_each_block!(a.m, w.n, 2 * w.pairs, acc, &mut out, ep, |blk| {
        let (i0, rows, width) = (blk.i0, blk.rows, blk.panel.width);
        let panel = w.panel(blk.panel.off, width);
        let sw = w.scales(blk.panel.j0, width);
        let mut r0 = 0;
        while r0 < rows {
            let r = ROWS.min(rows - r0);
            let mut sa = [0.0f32; ROWS];
            a.row_scales(i0 + r0, &mut sa[..r]);
            // Row `i0 + r0 + q`'s values start here; `int16::gemm` checked
            // that every tap's `2·seg_pairs` values of every row lie in `a.data`.
            let base = (i0 + r0) * a.lda;
            // Each 16-column half of the panel: pair rows of `2·width` i16.
            for half in 0..width / 16 {
                let (cols, sw) = (&panel[32 * half..], &sw[16 * half..]);
                let dst = &mut acc[r0 * NR + 16 * half..(r0 + r) * NR];
                // SAFETY: AVX2 runs here (this function's contract); the
                // pointers stay inside `a.data`, `panel`, `sw` and `acc`.
                unsafe {
                    match r {
                        6 => group::<6>(&a, base, w.seg_pairs, cols, 2 * width, &sa, sw, dst),
                        5 => group::<5>(&a, base, w.seg_pairs, cols, 2 * width, &sa, sw, dst),
                        4 => group::<4>(&a, base, w.seg_pairs, cols, 2 * width, &sa, sw, dst),
                        3 => group::<3>(&a, base, w.seg_pairs, cols, 2 * width, &sa, sw, dst),
                        2 => group::<2>(&a, base, w.seg_pairs, cols, 2 * width, &sa, sw, dst),
                        _ => group::<1>(&a, base, w.seg_pairs, cols, 2 * width, &sa, sw, dst),
                    }
                }
            }
            r0 += r;
        }
    });
}

/// Rows of a register block (× 2 vectors of 8 columns: 12 accumulators).
const ROWS: usize = 6;

/// `R` rows × 16 columns:
/// `acc[q·NR + j] = (Σ_t Σ_p a₂(base + q·lda + taps[t] + 2p)·cols[(t·pairs + p)·stride + 2j..][..2] as f32)·sa[q]·sw[j]`,
/// `a₂` a pair of i16 and the product `vpmaddwd`'s two-term dot product.
/// Per pair: the two weight vectors are loaded once, then each row's pair is
/// broadcast and multiplied into its two accumulators (12 accumulators, two
/// weights, one broadcast, one product: all 16 ymm registers, no spills).
///
/// # Safety
/// AVX2; every row `base + q·lda` (q < R) holds each tap's `2·pairs` values;
/// `cols` holds `(taps·pairs − 1)·stride + 32` values, `sw` 16, `acc`
/// `(R − 1)·NR + 16`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
#[allow(clippy::too_many_arguments)]
unsafe fn group<const R: usize>(a: &QRows, base: usize, pairs: usize, cols: &[i16], stride: usize, sa: &[f32; ROWS], sw: &[f32], acc: &mut [f32]) {
    debug_assert!(cols.len() >= (a.taps.len() * pairs - 1) * stride + 32 && sw.len() >= 16 && acc.len() >= (R - 1) * NR + 16 && R <= ROWS);
    let mut c = [[_mm256_setzero_si256(); 2]; R];
    let ap = a.data.as_ptr();
    let mut bp = cols.as_ptr();
    for &tap in a.taps {
        // SAFETY: see the function's contract.
        let at = unsafe { ap.add(base + tap) };
        for e in 0..pairs {
            // SAFETY: 2 × 16 i16 of this pair's weight row (contract).
            let (b0, b1) = unsafe { (_mm256_loadu_si256(bp.cast()), _mm256_loadu_si256(bp.add(16).cast())) };
            for (q, cq) in c.iter_mut().enumerate() {
                // SAFETY: two i16 of row q inside `a.data` (contract); unaligned read.
                let av = _mm256_set1_epi32(unsafe { at.add(q * a.lda + 2 * e).cast::<i32>().read_unaligned() });
                cq[0] = _mm256_add_epi32(cq[0], _mm256_madd_epi16(av, b0));
                cq[1] = _mm256_add_epi32(cq[1], _mm256_madd_epi16(av, b1));
            }
            bp = unsafe { bp.add(stride) };
        }
    }
    for (q, row) in c.iter().enumerate() {
        let s = _mm256_set1_ps(sa[q]);
        for (v, x) in row.iter().enumerate() {
            // SAFETY: `sw` holds 16 scales and `acc` row q's 16 values.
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
