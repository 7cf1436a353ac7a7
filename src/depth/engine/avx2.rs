//! The AVX2 product of [`super::gemm`] for x86-64 CPUs without AVX-512
//! (e.g. AMD Zen 1–3, most laptops before 2021): the register blocks of the
//! portable kernel (up to 12 rows × 32 columns) computed three rows at a time
//! in ymm accumulators (3 rows × 4 vectors = 12 of the 16 registers), `A`
//! broadcast straight from its rows, one FMA per (row, column, k) in the
//! order of `k` — the same operations in the same order as the AVX-512
//! kernel, so both give the same sums — then the portable epilogue
//! ([`super::gemm::store_rows`]).
//!
//! Invariant (as every kernel, see [`super::gemm`]): `C[i, j]` depends on row
//! `i` of `A` and column `j` of `W` only, so results do not depend on the batch.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

use super::gemm::{Epilogue, MR, NR, Out, PackedWeights, Rows, for_each_block};

/// See the module docs: the blocks of [`super::gemm::for_each_block!`],
/// three rows at a time.
///
/// Invariant: `C[i, j]` is the FMA chain over row `i`'s taps and values in
/// order (the AVX-512 kernel's sums), then the portable epilogue.
///
/// # Safety
/// AVX2 and FMA must be available; the buffers were checked by [`super::gemm::gemm`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub unsafe fn blocked(a: Rows<f32>, w: &PackedWeights, mut out: Out, ep: &Epilogue, acc: &mut Vec<f32>) {
    super::ops::grow(acc, MR * NR);
    // The macro writes the loops out here: the kernel compiles with this
    // function's target features.
    for_each_block!(a.m, w.n, w.k, acc, &mut out, ep, |blk| {
        let (rows, width) = (blk.rows, blk.panel.width);
        let panel = w.panel(blk.panel.off, width);
        let mut r0 = 0;
        while r0 < rows {
            let r = 3.min(rows - r0);
            // Row `i0 + r0 + q`'s values start here; `gemm` checked that
            // every tap's `seg_len` values of every row lie in `a.data`.
            let base = (blk.i0 + r0) * a.lda;
            let dst = &mut acc[r0 * NR..(r0 + r) * NR];
            // SAFETY: AVX2 + FMA run here (this function's contract); the
            // pointers stay inside `a.data` and `panel` as checked above.
            unsafe {
                match (r, width) {
                    (3, 32) => group::<3, 4>(&a, base, w.seg_len, panel, dst),
                    (2, 32) => group::<2, 4>(&a, base, w.seg_len, panel, dst),
                    (1, 32) => group::<1, 4>(&a, base, w.seg_len, panel, dst),
                    (3, _) => group::<3, 2>(&a, base, w.seg_len, panel, dst),
                    (2, _) => group::<2, 2>(&a, base, w.seg_len, panel, dst),
                    _ => group::<1, 2>(&a, base, w.seg_len, panel, dst),
                }
            }
            r0 += r;
        }
    });
}

/// `R` rows × `8·V` columns: `acc[q·NR + j] = Σ_t Σ_e a[base + q·lda + taps[t] + e]·panel[(t·len + e)·8V + j]`
/// (FMA, in the order of `t` then `e`).
///
/// # Safety
/// AVX2 + FMA; every row `base + q·lda` (q < R) holds each tap's `len`
/// values; `panel` holds `taps·len·8V` values; `acc` holds `R·NR`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn group<const R: usize, const V: usize>(a: &Rows<f32>, base: usize, len: usize, panel: &[f32], acc: &mut [f32]) {
    debug_assert!(panel.len() >= a.taps.len() * len * 8 * V && acc.len() >= R * NR);
    let mut c = [[_mm256_setzero_ps(); V]; R];
    let ap = a.data.as_ptr();
    let mut bp = panel.as_ptr();
    for &tap in a.taps {
        // SAFETY: see the function's contract.
        let at = unsafe { ap.add(base + tap) };
        for e in 0..len {
            let mut av = [_mm256_setzero_ps(); R];
            for (q, x) in av.iter_mut().enumerate() {
                *x = _mm256_set1_ps(unsafe { *at.add(q * a.lda + e) });
            }
            for v in 0..V {
                let bv = unsafe { _mm256_loadu_ps(bp.add(8 * v)) };
                for q in 0..R {
                    c[q][v] = _mm256_fmadd_ps(av[q], bv, c[q][v]);
                }
            }
            bp = unsafe { bp.add(8 * V) };
        }
    }
    for (q, row) in c.iter().enumerate() {
        for (v, x) in row.iter().enumerate() {
            // SAFETY: `acc` holds R·NR values and 8·V ≤ NR.
            unsafe { _mm256_storeu_ps(acc.as_mut_ptr().add(q * NR + 8 * v), *x) };
        }
    }
}

/// Not on x86-64: never called ([`super::isa::avx2_available`] is false).
///
/// # Safety
/// Never safe to call.
#[cfg(not(target_arch = "x86_64"))]
pub unsafe fn blocked(_a: Rows<f32>, _w: &PackedWeights, _out: Out, _ep: &Epilogue, _acc: &mut Vec<f32>) {
    unreachable!("AVX2 kernels exist only on x86-64")
}
