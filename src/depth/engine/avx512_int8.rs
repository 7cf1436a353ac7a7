//! The AVX-512 kernel of the 8-bit product ([`super::int8`]): one
//! `vpdpbusd` (AVX-512 VNNI) multiplies 64 byte pairs (four `k` steps of 16
//! columns: unsigned offset activations × signed weights) and adds the 16
//! four-term dot products to 16 i32 sums — 64 multiply-adds per
//! instruction, twice the int16 kernel's `vpdpwssd` ([`super::avx512_int16`]).
//!
//! Register blocks (32 zmm): up to 12 rows × one whole panel (2 vectors of
//! 16 columns for a 32-column panel, 1 for the last ≤ 16-column one): 24
//! accumulators, two weight vectors and a row's quad broadcast into a
//! register (`vpdpbusd` takes its broadcast memory operand as the *signed*
//! one, and the signed operand here is the weights). `vpdpbusd` does not
//! saturate and `|acc| ≤ k·255·127 < 2³¹` (see [`super::int8`]), so the sums
//! are the portable kernel's exact integers; the offset is taken out in i32
//! and the result is `((acc − 128·Σq_w) as f32)·s_a·s_w`, bit for bit the
//! portable kernel's, then [`super::gemm::store_rows`].
//!
//! Invariant (as every kernel, see [`super::gemm`]): `C[i, j]` depends on row
//! `i` of `A` (and its scale) and column `j` of `W` only.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

use super::gemm::{Epilogue, MR, NR, Out, for_each_block};
use super::int8::QWeights8;
use super::int16::{NARROW, QRows};

/// Whether this CPU runs [`blocked`]: AVX-512 F + BW and VNNI.
pub fn available() -> bool {
    super::avx512_int16::available()
}

/// See the module docs: the blocks of [`super::gemm::for_each_block!`], all
/// of a block's rows (≤ [`MR`] = 12) against its whole panel at once.
///
/// Invariant: exact i32 sums, the offset taken out in i32 and dequantized as
/// `(x as f32)·s_a·s_w`, so the result is the portable kernel's bit for bit.
///
/// # Safety
/// [`available`] must be true; the buffers were checked by
/// [`super::int8::gemm`] (`acc` holds `MR·NR` values).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
pub unsafe fn blocked(a: QRows<u8>, w: &QWeights8, mut out: Out, ep: &Epilogue, acc: &mut [f32]) {
    assert!(acc.len() >= MR * NR);
    let (mut sa, mut sa_block) = ([0.0f32; MR], usize::MAX);
    let narrow = w.narrow();
    for_each_block!(a.m, w.n, 4 * w.quads, acc, &mut out, ep, |blk| {
        let (i0, rows, width) = (blk.i0, blk.rows, blk.panel.width);
        let panel = w.panel(blk.panel.off, width);
        let (sw, zo) = (w.scales(blk.panel.j0, width), w.offsets(blk.panel.j0, width));
        if sa_block != i0 {
            a.row_scales(i0, &mut sa[..rows]);
            sa_block = i0;
        }
        // Row `i0 + q`'s bytes start here; `int8::gemm` checked that every
        // tap's `4·seg_quads` bytes of every row lie in `a.data`.
        let base = i0 * a.lda;
        macro_rules! dispatch {
            ($v:literal; $($r:literal)+) => {
                match rows {
                    // SAFETY: AVX-512 VNNI runs here (this function's
                    // contract); the pointers stay inside `a.data`, `panel`,
                    // `sw`, `zo` and `acc`.
                    $($r => unsafe { group::<$r, $v>(&a, base, w.seg_quads, panel, &sa, sw, zo, acc) },)+
                    _ => unreachable!("a block has 1..=MR rows"),
                }
            };
        }
        match (width, narrow) {
            (32, _) => dispatch!(2; 12 11 10 9 8 7 6 5 4 3 2 1),
            // A last panel of ≤ 8 columns (the only one with a narrow copy).
            (_, Some(nw)) if blk.panel.cols <= NARROW => {
                debug_assert_eq!(w.seg_quads % 2, 0, "narrow panels need whole pairs of quads per segment");
                macro_rules! narrow {
                    ($($r:literal)+) => {
                        match rows {
                            // SAFETY: as above; `nw` holds `quads/2` pairs of
                            // 64 bytes, and every pair's 8 bytes of a row lie
                            // inside its segment (`seg_quads` is even).
                            $($r => unsafe { super::avx512_int16::group_narrow::<$r, true>(a.data.as_ptr(), 1, a.lda, a.taps, base, w.seg_quads / 2, super::avx512_int16::panel_bytes(nw), &sa, sw, Some(zo), acc) },)+
                            _ => unreachable!("a block has 1..=MR rows"),
                        }
                    };
                }
                narrow!(12 11 10 9 8 7 6 5 4 3 2 1)
            }
            _ => dispatch!(1; 12 11 10 9 8 7 6 5 4 3 2 1),
        }
    });
}

/// `R` rows × `16·V` columns (the whole panel, `V` = 1 or 2 vectors):
/// `acc[q·NR + j] = ((Σ_t Σ_p u₄(base + q·lda + taps[t] + 4p)·cols[(t·quads + p)·16V + 4j..][..4]) − zo[j]) as f32 · sa[q] · sw[j]`,
/// `u₄` four offset bytes and the product `vpdpbusd`'s four-term dot product.
/// Per quad: the panel's `V` weight vectors are loaded once, then each row's
/// quad is broadcast and multiplied into its `V` accumulators.
///
/// # Safety
/// AVX-512 VNNI; every row `base + q·lda` (q < R) holds each tap's
/// `4·quads` bytes; `cols` holds `taps·quads·64V` values, `sw` and `zo` `16V`,
/// `acc` `(R − 1)·NR + 16V`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
#[inline]
#[allow(clippy::too_many_arguments)]
unsafe fn group<const R: usize, const V: usize>(a: &QRows<u8>, base: usize, quads: usize, cols: &[i8], sa: &[f32; MR], sw: &[f32], zo: &[i32], acc: &mut [f32]) {
    let stride = 64 * V;
    debug_assert!(
        cols.len() >= a.taps.len() * quads * stride && sw.len() >= 16 * V && zo.len() >= 16 * V && acc.len() >= (R - 1) * NR + 16 * V && R <= MR && MR == 12
    );
    let mut c = [[_mm512_setzero_si512(); V]; R];
    // Row q's quad is read at `g[q / 3] + (q % 3)·l` (`l` = the row stride in
    // bytes): four group pointers address all 12 rows with no per-row arithmetic.
    let l = a.lda;
    let ap = a.data.as_ptr();
    let mut bp = cols.as_ptr();
    for &tap in a.taps {
        // SAFETY: see the function's contract; the group pointers stay
        // inside `a.data` for the groups that have rows (q < R).
        let at = unsafe { ap.add(base + tap) };
        let mut g = super::avx512_int16::row_groups::<R>(at, l);
        for _ in 0..quads {
            let mut b = [_mm512_setzero_si512(); V];
            for (v, bv) in b.iter_mut().enumerate() {
                // SAFETY: 64 bytes of this quad's weight row (contract).
                *bv = unsafe { _mm512_loadu_si512(bp.add(64 * v).cast()) };
            }
            // Written out row by row (`q` a literal in each copy, so the
            // `q < R` tests fold away and the accumulators stay in registers).
            macro_rules! row {
                ($($q:literal)+) => {$(
                    if $q < R {
                        let gq = g[$q / 3];
                        let av: __m512i;
                        // Row q's quad broadcast with `[g]`, `[g + l]`, `[g + l*2]`
                        // addressing (as the int16 kernel's operands): written as
                        // `g[q / 3].add((q % 3)·l)`, LLVM chained the rows'
                        // addresses through one register (an `add` per row, in
                        // series), which held 16-column panels to half the
                        // 32-column ones' multiply-adds per second.
                        // SAFETY: reads the 4 bytes of row q's quad (contract).
                        unsafe {
                            match $q % 3 {
                                0 => std::arch::asm!("vpbroadcastd {a}, dword ptr [{g}]", a = out(zmm_reg) av, g = in(reg) gq, options(pure, readonly, nostack, preserves_flags)),
                                1 => std::arch::asm!("vpbroadcastd {a}, dword ptr [{g} + {l}]", a = out(zmm_reg) av, g = in(reg) gq, l = in(reg) l, options(pure, readonly, nostack, preserves_flags)),
                                _ => std::arch::asm!("vpbroadcastd {a}, dword ptr [{g} + {l}*2]", a = out(zmm_reg) av, g = in(reg) gq, l = in(reg) l, options(pure, readonly, nostack, preserves_flags)),
                            }
                        }
                        for v in 0..V {
                            let x = &mut c[$q][v];
                            // `x += Σ quads u·w`: `vpdpbusd` (unsigned first operand).
                            // SAFETY: registers only.
                            unsafe {
                                std::arch::asm!("vpdpbusd {x}, {a}, {b}", x = inout(zmm_reg) *x, a = in(zmm_reg) av, b = in(zmm_reg) b[v], options(pure, nomem, nostack, preserves_flags));
                            }
                        }
                    }
                )+};
            }
            row!(0 1 2 3 4 5 6 7 8 9 10 11);
            for gt in g.iter_mut() {
                *gt = gt.wrapping_add(4);
            }
            // SAFETY: the next quad's row (or one past the panel's end, not read).
            bp = unsafe { bp.add(stride) };
        }
    }
    for (q, row) in c.iter().enumerate() {
        let s = _mm512_set1_ps(sa[q]);
        for (v, x) in row.iter().enumerate() {
            // SAFETY: `sw` and `zo` hold 16V values and `acc` row q's 16V values.
            unsafe {
                let x = _mm512_sub_epi32(*x, _mm512_loadu_si512(zo.as_ptr().add(16 * v).cast()));
                let f = _mm512_mul_ps(_mm512_mul_ps(_mm512_cvtepi32_ps(x), s), _mm512_loadu_ps(sw.as_ptr().add(16 * v)));
                _mm512_storeu_ps(acc.as_mut_ptr().add(q * NR + 16 * v), f);
            }
        }
    }
}

/// Not on x86-64: never called ([`available`] is false).
///
/// # Safety
/// Never safe to call.
#[cfg(not(target_arch = "x86_64"))]
pub unsafe fn blocked(_a: QRows<u8>, _w: &QWeights8, _out: Out, _ep: &Epilogue, _acc: &mut [f32]) {
    unreachable!("AVX-512 kernels exist only on x86-64")
}
