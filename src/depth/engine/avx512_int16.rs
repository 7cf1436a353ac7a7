//! The AVX-512 kernel of the integer product ([`super::int16`]): one
//! `vpdpwssd` (AVX-512 VNNI) multiplies 32 i16 pairs (two `k` steps of 16
//! columns) and adds the 16 two-term dot products to 16 i32 sums — 32
//! multiply-adds per instruction against the AVX2 kernel's 16 per
//! `vpmaddwd` + `vpaddd` pair ([`super::avx2_int16`]).
//!
//! Register blocks (32 zmm): up to 12 rows × one whole panel (2 vectors of
//! 16 columns for a 32-column panel, 1 for the last ≤ 16-column one), each
//! row's `A` pair broadcast from memory: 24 accumulators, two weight vectors
//! and a broadcast (a last panel of ≤ 8 columns: two pairs per instruction,
//! [`group_narrow`]). `vpdpwssd` does not saturate, and every partial sum is
//! bounded as in [`super::int16`] (`|acc| ≤ k·Q_A·Q_W < 2³¹`), so the sums are
//! the AVX2 and portable kernels' exact integers and the result is theirs
//! bit for bit: `(acc as f32)·s_a·s_w`, then [`super::gemm::store_rows`].
//!
//! Invariant (as every kernel, see [`super::gemm`]): `C[i, j]` depends on row
//! `i` of `A` (and its scale) and column `j` of `W` only.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

use super::gemm::{Epilogue, MR, NR, Out, for_each_block};
use super::int16::{NARROW, QRows, QWeights};

/// Whether this CPU runs [`blocked`]: AVX-512 F + BW and VNNI.
pub fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512bw") && std::is_x86_feature_detected!("avx512vnni")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// See the module docs: the blocks of [`super::gemm::for_each_block!`], all
/// of a block's rows (≤ [`MR`] = 12) against its whole panel at once.
///
/// Invariant: exact i32 sums, dequantized as `(acc as f32)·s_a·s_w`, so the
/// result is the portable kernel's (`int16::blocked_portable`) bit for bit.
///
/// # Safety
/// [`available`] must be true; the buffers were checked by
/// [`super::int16::gemm`] (`acc` holds `MR·NR` values).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
pub unsafe fn blocked(a: QRows, w: &QWeights, mut out: Out, ep: &Epilogue, acc: &mut [f32]) {
    assert!(acc.len() >= MR * NR);
    // The row block's scales, taken when its first panel comes.
    let (mut sa, mut sa_block) = ([0.0f32; MR], usize::MAX);
    let narrow = w.narrow();
    // The macro writes the loops out here: the kernel compiles with this
    // function's target features.
    for_each_block!(a.m, w.n, 2 * w.pairs, acc, &mut out, ep, |blk| {
        let (i0, rows, width) = (blk.i0, blk.rows, blk.panel.width);
        let panel = w.panel(blk.panel.off, width);
        let sw = w.scales(blk.panel.j0, width);
        if sa_block != i0 {
            a.row_scales(i0, &mut sa[..rows]);
            sa_block = i0;
        }
        // Row `i0 + q`'s values start here; `int16::gemm` checked that every
        // tap's `2·seg_pairs` values of every row lie in `a.data`.
        let base = i0 * a.lda;
        macro_rules! dispatch {
            ($v:literal; $($r:literal)+) => {
                match rows {
                    // SAFETY: AVX-512 VNNI runs here (this function's
                    // contract); the pointers stay inside `a.data`, `panel`,
                    // `sw` and `acc`.
                    $($r => unsafe { group::<$r, $v>(&a, base, w.seg_pairs, panel, &sa, sw, acc) },)+
                    _ => unreachable!("a block has 1..=MR rows"),
                }
            };
        }
        match (width, narrow) {
            (32, _) => dispatch!(2; 12 11 10 9 8 7 6 5 4 3 2 1),
            // A last panel of ≤ 8 columns (the only one with a narrow copy).
            (_, Some(nw)) if blk.panel.cols <= NARROW => {
                debug_assert_eq!(w.seg_pairs % 2, 0, "narrow panels need whole quads per segment");
                macro_rules! narrow {
                    ($($r:literal)+) => {
                        match rows {
                            // SAFETY: as above; `nw` holds `pairs/2` quads of
                            // 32 i16, and every quad's 8 bytes of a row lie
                            // inside its segment (`seg_pairs` is even).
                            $($r => unsafe { group_narrow::<$r, false>(a.data.as_ptr().cast(), 2, a.lda, a.taps, base, w.seg_pairs / 2, panel_bytes(nw), &sa, sw, None, acc) },)+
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
/// `acc[q·NR + j] = (Σ_t Σ_p a₂(base + q·lda + taps[t] + 2p)·cols[(t·pairs + p)·16V + 2j..][..2] as f32)·sa[q]·sw[j]`,
/// `a₂` a pair of i16 and the product `vpdpwssd`'s two-term dot product.
/// Per pair: the panel's `V` weight vectors are loaded once, then each row's
/// pair is broadcast into its `V` accumulators.
///
/// # Safety
/// AVX-512 VNNI; every row `base + q·lda` (q < R) holds each tap's
/// `2·pairs` values; `cols` holds `taps·pairs·32V` values, `sw` `16V`, `acc`
/// `(R − 1)·NR + 16V`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
#[inline]
unsafe fn group<const R: usize, const V: usize>(a: &QRows, base: usize, pairs: usize, cols: &[i16], sa: &[f32; MR], sw: &[f32], acc: &mut [f32]) {
    let stride = 32 * V;
    debug_assert!(cols.len() >= a.taps.len() * pairs * stride && sw.len() >= 16 * V && acc.len() >= (R - 1) * NR + 16 * V && R <= MR && MR == 12);
    let mut c = [[_mm512_setzero_si512(); V]; R];
    // Row q's pair is read at `g[q / 3] + (q % 3)·l` bytes (`l` = the row
    // stride in bytes): four group pointers and one stride register address
    // all 12 rows, as `[g]`, `[g + l]`, `[g + l*2]`, with no per-row arithmetic.
    let l = a.lda * 2;
    let ap = a.data.as_ptr().cast::<u8>();
    let mut bp = cols.as_ptr();
    for &tap in a.taps {
        // SAFETY: see the function's contract; the group pointers stay
        // inside `a.data` for the groups that have rows (q < R).
        let at = unsafe { ap.add(2 * (base + tap)) };
        let mut g = row_groups::<R>(at, l);
        for _ in 0..pairs {
            let mut b = [_mm512_setzero_si512(); V];
            for (v, bv) in b.iter_mut().enumerate() {
                // SAFETY: 32 i16 of this pair's weight row (contract).
                *bv = unsafe { _mm512_loadu_si512(bp.add(32 * v).cast()) };
            }
            // Written out row by row (`q` a literal in each copy, so the
            // `q < R` tests and `q % 3` fold away and the accumulators stay in
            // registers; as a loop over `q`, LLVM kept 12-row blocks' sums on
            // the stack).
            macro_rules! row {
                ($($q:literal)+) => {$(
                    if $q < R {
                        let gq = g[$q / 3];
                        for v in 0..V {
                            let bv = b[v];
                            let x = &mut c[$q][v];
                            // `x += Σ pairs b·a` as one `vpdpwssd` with row
                            // q's pair broadcast from memory (the intrinsic
                            // `_mm512_dpwssd_epi32` is split by LLVM's generic
                            // x86-64 tuning into `vpmaddwd` + `vpaddd`).
                            // SAFETY: reads the 4 bytes of row q's pair (contract).
                            unsafe {
                                match $q % 3 {
                                    0 => std::arch::asm!("vpdpwssd {x}, {b}, dword ptr [{g}]{{1to16}}", x = inout(zmm_reg) *x, b = in(zmm_reg) bv, g = in(reg) gq, options(pure, readonly, nostack, preserves_flags)),
                                    1 => std::arch::asm!("vpdpwssd {x}, {b}, dword ptr [{g} + {l}]{{1to16}}", x = inout(zmm_reg) *x, b = in(zmm_reg) bv, g = in(reg) gq, l = in(reg) l, options(pure, readonly, nostack, preserves_flags)),
                                    _ => std::arch::asm!("vpdpwssd {x}, {b}, dword ptr [{g} + {l}*2]{{1to16}}", x = inout(zmm_reg) *x, b = in(zmm_reg) bv, g = in(reg) gq, l = in(reg) l, options(pure, readonly, nostack, preserves_flags)),
                                }
                            }
                        }
                    }
                )+};
            }
            row!(0 1 2 3 4 5 6 7 8 9 10 11);
            for gt in g.iter_mut() {
                *gt = gt.wrapping_add(4);
            }
            // SAFETY: the next pair's row (or one past the panel's end, not read).
            bp = unsafe { bp.add(stride) };
        }
    }
    for (q, row) in c.iter().enumerate() {
        let s = _mm512_set1_ps(sa[q]);
        for (v, x) in row.iter().enumerate() {
            // SAFETY: `sw` holds 16V scales and `acc` row q's 16V values.
            unsafe {
                let f = _mm512_mul_ps(_mm512_mul_ps(_mm512_cvtepi32_ps(*x), s), _mm512_loadu_ps(sw.as_ptr().add(16 * v)));
                _mm512_storeu_ps(acc.as_mut_ptr().add(q * NR + 16 * v), f);
            }
        }
    }
}

/// `R` rows × a narrow panel (≤ [`NARROW`] columns), for both integer
/// precisions: [`QWeights::narrow`] with `U8 = false` (`vpdpwssd`, two i16
/// pairs per step), `int8::QWeights8::narrow` with `U8 = true` (`vpdpbusd`,
/// two offset-byte quads per step). Per step the row's 8 bytes are
/// broadcast as a qword, so lane `2j + e` multiplies group `2P + e` by
/// column `j`'s; at the end lanes `2j` and `2j + 1` are added
/// ([`narrow_sums`]), the weights' offset sums `zo` taken out (int8), and
/// `(acc as f32)·sa·sw` stored. The i32 sums are exact and bounded as in
/// [`super::int16`] / [`super::int8`], so column `j`'s is the pair / quad
/// kernels' (and the portable kernels') integer and the result the same
/// bits — with half the multiply instructions and broadcasts of a
/// 16-column panel, half of whose lanes would multiply zero columns.
///
/// Row `q`'s operand of tap `t` starts at byte `elem·(base + q·lda + taps[t])`
/// of `data` (`elem` = 2 for i16, 1 for bytes).
///
/// # Safety
/// AVX-512 VNNI; every row `base + q·lda` (q < R) holds each tap's
/// `8·steps` bytes; `cols` holds `taps·steps·64` bytes, `sw` (and `zo`) 8
/// values, `acc` `(R − 1)·NR + 8`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
#[inline]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn group_narrow<const R: usize, const U8: bool>(
    data: *const u8,
    elem: usize,
    lda: usize,
    taps: &[usize],
    base: usize,
    steps: usize,
    cols: &[u8],
    sa: &[f32; MR],
    sw: &[f32],
    zo: Option<&[i32]>,
    acc: &mut [f32],
) {
    debug_assert!(
        cols.len() >= taps.len() * steps * 64 && sw.len() >= NARROW && zo.is_none_or(|z| z.len() >= NARROW) && acc.len() >= (R - 1) * NR + NARROW && R <= MR && MR == 12
    );
    let mut c = [_mm512_setzero_si512(); R];
    // Row addressing as in `group`: row q at `g[q / 3] + (q % 3)·l`.
    let l = lda * elem;
    let mut bp = cols.as_ptr();
    for &tap in taps {
        // SAFETY: see the function's contract.
        let at = unsafe { data.add(elem * (base + tap)) };
        let mut g = row_groups::<R>(at, l);
        for _ in 0..steps {
            // SAFETY: 64 bytes of this step's weights (contract).
            let bv = unsafe { _mm512_loadu_si512(bp.cast()) };
            // One copy per row literal and per instruction (`U8` is a
            // constant), as asm: see `group` (and, for the broadcast
            // addressing, `avx512_int8::group`).
            macro_rules! row {
                ($($q:literal)+) => {$(
                    if $q < R {
                        let gq = g[$q / 3];
                        let x = &mut c[$q];
                        // SAFETY: reads the 8 bytes of row q's step (contract).
                        unsafe {
                            match ($q % 3, U8) {
                                (0, false) => std::arch::asm!("vpbroadcastq {t}, qword ptr [{g}]", "vpdpwssd {x}, {b}, {t}", x = inout(zmm_reg) *x, b = in(zmm_reg) bv, t = out(zmm_reg) _, g = in(reg) gq, options(pure, readonly, nostack, preserves_flags)),
                                (1, false) => std::arch::asm!("vpbroadcastq {t}, qword ptr [{g} + {l}]", "vpdpwssd {x}, {b}, {t}", x = inout(zmm_reg) *x, b = in(zmm_reg) bv, t = out(zmm_reg) _, g = in(reg) gq, l = in(reg) l, options(pure, readonly, nostack, preserves_flags)),
                                (_, false) => std::arch::asm!("vpbroadcastq {t}, qword ptr [{g} + {l}*2]", "vpdpwssd {x}, {b}, {t}", x = inout(zmm_reg) *x, b = in(zmm_reg) bv, t = out(zmm_reg) _, g = in(reg) gq, l = in(reg) l, options(pure, readonly, nostack, preserves_flags)),
                                // `vpdpbusd`: the unsigned (activation) bytes first.
                                (0, true) => std::arch::asm!("vpbroadcastq {t}, qword ptr [{g}]", "vpdpbusd {x}, {t}, {b}", x = inout(zmm_reg) *x, b = in(zmm_reg) bv, t = out(zmm_reg) _, g = in(reg) gq, options(pure, readonly, nostack, preserves_flags)),
                                (1, true) => std::arch::asm!("vpbroadcastq {t}, qword ptr [{g} + {l}]", "vpdpbusd {x}, {t}, {b}", x = inout(zmm_reg) *x, b = in(zmm_reg) bv, t = out(zmm_reg) _, g = in(reg) gq, l = in(reg) l, options(pure, readonly, nostack, preserves_flags)),
                                (_, true) => std::arch::asm!("vpbroadcastq {t}, qword ptr [{g} + {l}*2]", "vpdpbusd {x}, {t}, {b}", x = inout(zmm_reg) *x, b = in(zmm_reg) bv, t = out(zmm_reg) _, g = in(reg) gq, l = in(reg) l, options(pure, readonly, nostack, preserves_flags)),
                            }
                        }
                    }
                )+};
            }
            row!(0 1 2 3 4 5 6 7 8 9 10 11);
            for gt in g.iter_mut() {
                *gt = gt.wrapping_add(8);
            }
            // SAFETY: the next step (or one past the panel's end, not read).
            bp = unsafe { bp.add(64) };
        }
    }
    // SAFETY: `sw` (and `zo`) hold 8 values (contract); no offsets: zero.
    let swv = unsafe { _mm256_loadu_ps(sw.as_ptr()) };
    let zov = match zo {
        Some(z) => unsafe { _mm256_loadu_si256(z.as_ptr().cast()) },
        None => _mm256_setzero_si256(),
    };
    for (q, x) in c.iter().enumerate() {
        // The column sums less the weights' offset sums (exact: x − 0 = x).
        let sums = _mm256_sub_epi32(narrow_sums(*x), zov);
        let f = _mm256_mul_ps(_mm256_mul_ps(_mm256_cvtepi32_ps(sums), _mm256_set1_ps(sa[q])), swv);
        // SAFETY: `acc` holds row q's 8 values (contract).
        unsafe { _mm256_storeu_ps(acc.as_mut_ptr().add(q * NR), f) };
    }
}

/// Integers whose every byte is initialised (no padding), so their memory
/// can be read as bytes ([`panel_bytes`]).
pub(super) trait PanelInt: Copy {}
impl PanelInt for i16 {}
impl PanelInt for i8 {}

/// The bytes of an i16 or i8 weight panel, the form [`group_narrow`] reads.
pub(super) fn panel_bytes<T: PanelInt>(p: &[T]) -> &[u8] {
    // SAFETY: i16 and i8 have no padding and any alignment suits u8; the
    // bytes are those of `p`, borrowed for as long.
    unsafe { std::slice::from_raw_parts(p.as_ptr().cast::<u8>(), std::mem::size_of_val(p)) }
}

/// The four row-group pointers of an `R`-row block whose first row's
/// operand is at `at` (`l` = the row stride in bytes): row `q` is read at
/// `g[q / 3] + (q % 3)·l`, so `[g]`, `[g + l]`, `[g + l*2]` address all 12
/// rows with no per-row arithmetic (the groups past `R` stay at `at`, never read).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub(super) fn row_groups<const R: usize>(at: *const u8, l: usize) -> [*const u8; 4] {
    let mut g = [at; 4];
    for (t, gt) in g.iter_mut().enumerate().take(R.div_ceil(3)) {
        *gt = at.wrapping_add(3 * t * l);
    }
    g
}

/// The 8 column sums of a narrow panel's accumulator: lane `2j + 1` added
/// onto lane `2j`, then the low i32 of every i64 ([`group_narrow`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn narrow_sums(x: __m512i) -> __m256i {
    _mm512_cvtepi64_epi32(_mm512_add_epi32(x, _mm512_srli_epi64::<32>(x)))
}

/// Not on x86-64: never called ([`available`] is false).
///
/// # Safety
/// Never safe to call.
#[cfg(not(target_arch = "x86_64"))]
pub unsafe fn blocked(_a: QRows, _w: &QWeights, _out: Out, _ep: &Epilogue, _acc: &mut [f32]) {
    unreachable!("AVX-512 kernels exist only on x86-64")
}
