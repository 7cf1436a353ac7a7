//! The AMX-BF16 product of [`super::gemm`]: `C` in 32 × 32 blocks of four
//! 16 × 16 f32 tiles, `tdpbf16ps` over `k` in steps of 32.
//!
//! Layouts:
//! - `A` in bf16 rows of stride `lda`; each weight segment (tap) is read as
//!   `seg_len` values padded to a multiple of 32 ([`Rows::taps`] give the
//!   segment offsets). Dense rows are converted per call ([`convert_rows`]),
//!   convolutions build their padded bf16 map directly (`layers::Conv`).
//!   Rows past `m` (up to the next multiple of 32) are read and dropped, so
//!   the buffer must hold them.
//! - `W` is packed once ([`pack_tiles`]) as `[n/16][k₃₂/32]` tiles in VNNI
//!   order: tile row `p` holds `W[2p][j], W[2p+1][j]` for its 16 columns `j`.
//!
//! Tile registers: `tmm0–3` accumulators (rows 0–15 / 16–31 × columns
//! 0–15 / 16–31 of the block), `tmm4–5` the two `A` tiles, `tmm6–7` the two
//! `W` tiles. The instructions are written with `asm!` (the AMX intrinsics
//! are not stable Rust); no other code uses the tile registers, so they
//! keep their values from one `asm!` block to the next. The tile
//! configuration is loaded on every call.

use super::gemm::{DROPPED, Epilogue, Out, PackedWeights, Rows};
use super::math::to_bf16_bits;

/// bf16 values per tile row (64 bytes).
const TK: usize = 32;
/// Rows (and f32 columns) of a tile.
const TM: usize = 16;
/// u16 values per packed `W` tile.
const TILE: usize = TM * TK;

/// `w [segments·seg_len, n]` (row-major f32) → bf16 VNNI tiles
/// `[n₁₆/16][segments·seg₃₂/32][16][16][2]`, each segment zero-padded to a
/// multiple of 32 rows.
pub fn pack_tiles(w: &[f32], segments: usize, seg_len: usize, n: usize) -> Vec<u16> {
    let segp = seg_len.next_multiple_of(TK);
    let (kb, nb) = (segments * segp / TK, n.div_ceil(TM));
    let mut out = vec![0u16; nb * kb * TILE];
    for b in 0..nb {
        for kk in 0..kb {
            let tile = &mut out[(b * kb + kk) * TILE..][..TILE];
            for p in 0..TM {
                for j in 0..TM {
                    for e in 0..2 {
                        let kp = kk * TK + 2 * p + e;
                        let (t, within) = (kp / segp, kp % segp);
                        let col = b * TM + j;
                        if within < seg_len && col < n {
                            tile[p * 2 * TM + 2 * j + e] = to_bf16_bits(w[(t * seg_len + within) * n + col]);
                        }
                    }
                }
            }
        }
    }
    out
}

/// See the module docs. `acc` is a reused buffer.
pub fn gemm(a: Rows<u16>, w: &PackedWeights, mut out: Out, ep: &Epilogue, acc: &mut Vec<f32>) {
    let n = w.n;
    let segp = w.seg_len.next_multiple_of(TK);
    let per_seg = segp / TK;
    let kb = w.segments * per_seg;
    // Byte offset of each k-block's A tile within a row block.
    let offs: Vec<usize> = (0..kb).map(|k| 2 * (a.taps[k / per_seg] + (k % per_seg) * TK)).collect();
    let nb = n.div_ceil(TM);
    super::ops::grow(acc, 4 * TM * TM);
    let tiles = w.tiles();
    let base = super::avx512::out_base(&mut out);
    let stride_a = a.lda * 2;
    // SAFETY: AMX was checked by the callers (`gemm`, `gemm_bf16`).
    unsafe { configure() };
    let mut dst = [std::ptr::null_mut::<f32>(); 2 * TM];
    let mut i0 = 0;
    while i0 < a.m {
        let rows = (a.m - i0).min(2 * TM);
        let two_rows = rows > TM;
        let mut row_offs = [DROPPED; 2 * TM];
        out.offsets(i0, &mut row_offs[..rows]);
        let mut b = 0;
        while b < nb {
            let two_cols = b + 1 < nb;
            let a0 = a.data[i0 * a.lda..].as_ptr();
            let w0 = tiles[b * kb * TILE..].as_ptr();
            // SAFETY: `a0` has 32 (padded) rows of every tap's `segp` bf16 values
            // at stride `stride_a` (checked by the callers); `w0` has `kb`
            // tiles for column block `b` (and, with `two_cols`, `kb` more
            // right after for `b + 1`); `acc` holds 32 × 32 f32.
            unsafe { block(two_rows, two_cols, &offs, a0, stride_a, w0, acc.as_mut_ptr()) };
            let cols = ((if two_cols { 2 } else { 1 }) * TM).min(n - b * TM);
            for (d, o) in dst.iter_mut().zip(&row_offs) {
                *d = match *o {
                    DROPPED => std::ptr::null_mut(),
                    // SAFETY: the callers checked that every row's `n` columns fit.
                    o => unsafe { base.add(o + b * TM) },
                };
            }
            let e = super::avx512::EpPtrs {
                bias: ep.bias.map_or(std::ptr::null(), |v| v[b * TM..].as_ptr()),
                scale: ep.scale.map_or(std::ptr::null(), |v| v[b * TM..].as_ptr()),
                act: ep.act,
                accumulate: ep.accumulate,
                cols,
            };
            // SAFETY: AVX-512 comes with AMX; `acc` holds the block, `dst` as above.
            unsafe { super::avx512::store_block(acc.as_ptr(), 2 * TM, rows, &dst, &e) };
            b += if two_cols { 2 } else { 1 };
        }
        i0 += rows;
    }
}

/// Rounds `m` rows of `k` f32 (stride `lda`) to bf16 rows of `kp` (zero-padded)
/// with AVX-512 BF16 (`vcvtne2ps2bf16`, round to nearest even).
#[cfg(target_arch = "x86_64")]
pub fn convert_rows(m: usize, a: &[f32], lda: usize, k: usize, kp: usize, out: &mut [u16]) {
    assert!(super::isa::avx512_available() && kp >= k && kp % TK == 0 && out.len() >= m * kp);
    assert!(m == 0 || a.len() >= (m - 1) * lda + k);
    // SAFETY: AVX-512 BF16 is available (asserted); the lengths were checked.
    unsafe { convert_rows_avx512(m, a, lda, k, kp, out) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bf16,avx512bw")]
unsafe fn convert_rows_avx512(m: usize, a: &[f32], lda: usize, k: usize, kp: usize, out: &mut [u16]) {
    use std::arch::x86_64::*;
    for i in 0..m {
        let src = &a[i * lda..i * lda + k];
        let dst = &mut out[i * kp..(i + 1) * kp];
        let mut kk = 0;
        while kk < kp {
            let load = |off: usize| {
                let len = k.saturating_sub(kk + off).min(16);
                if len == 0 {
                    return _mm512_setzero_ps();
                }
                let mask: __mmask16 = if len == 16 { 0xffff } else { ((1u32 << len) - 1) as u16 };
                // SAFETY: `mask` selects only the `len` values left in `src`.
                unsafe { _mm512_maskz_loadu_ps(mask, src.as_ptr().add(kk + off)) }
            };
            let (lo, hi) = (load(0), load(16));
            let packed: __m512bh = _mm512_cvtne2ps_pbh(hi, lo);
            // SAFETY: `kp` is a multiple of 32, so 32 u16 fit from `kk`.
            unsafe { _mm512_storeu_si512(dst.as_mut_ptr().add(kk).cast(), std::mem::transmute::<__m512bh, __m512i>(packed)) };
            kk += TK;
        }
    }
}

#[cfg(not(target_arch = "x86_64"))]
pub fn convert_rows(_m: usize, _a: &[f32], _lda: usize, _k: usize, _kp: usize, _out: &mut [u16]) {
    unreachable!("AMX exists only on x86-64")
}

/// Loads palette 1 with eight 16-row × 64-byte tiles.
///
/// # Safety
/// AMX must be available and permitted ([`super::isa::amx_available`]).
#[cfg(target_arch = "x86_64")]
unsafe fn configure() {
    #[repr(C, align(64))]
    struct TileConfig([u8; 64]);
    let mut cfg = TileConfig([0; 64]);
    cfg.0[0] = 1; // palette
    for t in 0..8 {
        cfg.0[16 + 2 * t] = 64; // bytes per row
        cfg.0[48 + t] = TM as u8; // rows
    }
    // SAFETY: a valid palette-1 configuration.
    unsafe { std::arch::asm!("ldtilecfg [{}]", in(reg) cfg.0.as_ptr(), options(nostack, readonly)) };
}

#[cfg(not(target_arch = "x86_64"))]
unsafe fn configure() {
    unreachable!("AMX exists only on x86-64")
}

/// One 32 × 32 (or 16-row / 16-column) block: `acc [32][32] = A·W` over the
/// k-blocks whose A-tile byte offsets are `offs`.
///
/// # Safety
/// See the call in [`gemm`].
#[cfg(target_arch = "x86_64")]
unsafe fn block(two_rows: bool, two_cols: bool, offs: &[usize], a: *const u16, stride_a: usize, w: *const u16, acc: *mut f32) {
    use std::arch::asm;
    let kb = offs.len();
    let a1 = unsafe { a.byte_add(TM * stride_a) };
    let w1 = unsafe { w.add(kb * TILE) };
    let c_stride = 2 * TM * 4; // bytes per acc row
    let c01 = unsafe { acc.byte_add(TM * 4) };
    let c10 = unsafe { acc.byte_add(TM * c_stride) };
    let c11 = unsafe { acc.byte_add(TM * c_stride + TM * 4) };
    let o = offs.as_ptr();
    // SAFETY (all blocks): pointers and counts as the caller guarantees; the
    // tile registers are used by no other code.
    unsafe {
        match (two_rows, two_cols) {
            (true, true) => asm!(
                "tilezero tmm0", "tilezero tmm1", "tilezero tmm2", "tilezero tmm3",
                "2:",
                "mov {t}, qword ptr [{o}]",
                "lea {p}, [{a0} + {t}]",
                "tileloadd tmm4, [{p} + {sa}*1]",
                "lea {p}, [{a1} + {t}]",
                "tileloadd tmm5, [{p} + {sa}*1]",
                "tileloadd tmm6, [{w0} + {sw}*1]",
                "tileloadd tmm7, [{w1} + {sw}*1]",
                "tdpbf16ps tmm0, tmm4, tmm6",
                "tdpbf16ps tmm1, tmm4, tmm7",
                "tdpbf16ps tmm2, tmm5, tmm6",
                "tdpbf16ps tmm3, tmm5, tmm7",
                "add {o}, 8", "add {w0}, 1024", "add {w1}, 1024",
                "dec {n}", "jnz 2b",
                o = inout(reg) o => _, t = out(reg) _, p = out(reg) _,
                a0 = in(reg) a, a1 = in(reg) a1, w0 = inout(reg) w => _, w1 = inout(reg) w1 => _,
                n = inout(reg) kb => _, sa = in(reg) stride_a, sw = in(reg) 64usize,
                options(nostack),
            ),
            (true, false) => asm!(
                "tilezero tmm0", "tilezero tmm2",
                "2:",
                "mov {t}, qword ptr [{o}]",
                "lea {p}, [{a0} + {t}]",
                "tileloadd tmm4, [{p} + {sa}*1]",
                "lea {p}, [{a1} + {t}]",
                "tileloadd tmm5, [{p} + {sa}*1]",
                "tileloadd tmm6, [{w0} + {sw}*1]",
                "tdpbf16ps tmm0, tmm4, tmm6",
                "tdpbf16ps tmm2, tmm5, tmm6",
                "add {o}, 8", "add {w0}, 1024",
                "dec {n}", "jnz 2b",
                o = inout(reg) o => _, t = out(reg) _, p = out(reg) _,
                a0 = in(reg) a, a1 = in(reg) a1, w0 = inout(reg) w => _,
                n = inout(reg) kb => _, sa = in(reg) stride_a, sw = in(reg) 64usize,
                options(nostack),
            ),
            (false, true) => asm!(
                "tilezero tmm0", "tilezero tmm1",
                "2:",
                "mov {t}, qword ptr [{o}]",
                "lea {p}, [{a0} + {t}]",
                "tileloadd tmm4, [{p} + {sa}*1]",
                "tileloadd tmm6, [{w0} + {sw}*1]",
                "tileloadd tmm7, [{w1} + {sw}*1]",
                "tdpbf16ps tmm0, tmm4, tmm6",
                "tdpbf16ps tmm1, tmm4, tmm7",
                "add {o}, 8", "add {w0}, 1024", "add {w1}, 1024",
                "dec {n}", "jnz 2b",
                o = inout(reg) o => _, t = out(reg) _, p = out(reg) _,
                a0 = in(reg) a, w0 = inout(reg) w => _, w1 = inout(reg) w1 => _,
                n = inout(reg) kb => _, sa = in(reg) stride_a, sw = in(reg) 64usize,
                options(nostack),
            ),
            (false, false) => asm!(
                "tilezero tmm0",
                "2:",
                "mov {t}, qword ptr [{o}]",
                "lea {p}, [{a0} + {t}]",
                "tileloadd tmm4, [{p} + {sa}*1]",
                "tileloadd tmm6, [{w0} + {sw}*1]",
                "tdpbf16ps tmm0, tmm4, tmm6",
                "add {o}, 8", "add {w0}, 1024",
                "dec {n}", "jnz 2b",
                o = inout(reg) o => _, t = out(reg) _, p = out(reg) _,
                a0 = in(reg) a, w0 = inout(reg) w => _,
                n = inout(reg) kb => _, sa = in(reg) stride_a, sw = in(reg) 64usize,
                options(nostack),
            ),
        }
        // The accumulators that hold a result (the others are never read).
        asm!("tilestored [{c} + {sc}*1], tmm0", c = in(reg) acc, sc = in(reg) c_stride, options(nostack));
        if two_cols {
            asm!("tilestored [{c} + {sc}*1], tmm1", c = in(reg) c01, sc = in(reg) c_stride, options(nostack));
        }
        if two_rows {
            asm!("tilestored [{c} + {sc}*1], tmm2", c = in(reg) c10, sc = in(reg) c_stride, options(nostack));
        }
        if two_rows && two_cols {
            asm!("tilestored [{c} + {sc}*1], tmm3", c = in(reg) c11, sc = in(reg) c_stride, options(nostack));
        }
    }
}

#[cfg(not(target_arch = "x86_64"))]
unsafe fn block(_: bool, _: bool, _: &[usize], _: *const u16, _: usize, _: *const u16, _: *mut f32) {
    unreachable!("AMX exists only on x86-64")
}
