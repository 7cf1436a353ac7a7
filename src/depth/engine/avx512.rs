//! The AVX-512 product of [`super::gemm`]: blocks of up to 12 rows × 32
//! columns held in 24 zmm accumulators, `A` broadcast straight from its rows
//! (no packing), one FMA per (row, vector, k), and the epilogue applied on the
//! registers with masked stores.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

use super::gemm::{Act, DROPPED, Epilogue, MR, NR, Out, PackedWeights, Rows};

/// See the module docs.
///
/// # Safety
/// AVX-512F/BW/DQ/VL and FMA must be available; the buffers were checked by
/// [`super::gemm::gemm`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,fma")]
pub unsafe fn blocked(a: Rows<f32>, w: &PackedWeights, mut out: Out, ep: &Epilogue) {
    let n = w.n;
    let mut i0 = 0;
    let mut dst = [std::ptr::null_mut::<f32>(); MR];
    let base = out_base(&mut out);
    let mut acc = [0.0f32; MR * NR];
    let lda_bytes = a.lda * 4;
    let tap_bytes: Vec<usize> = a.taps.iter().map(|t| t * 4).collect();
    // Rows (from 0) whose every tap segment lies inside `a.data`.
    let reach = a.taps.iter().max().copied().unwrap_or(0) + w.seg_len;
    let readable_rows = if a.data.len() >= reach { (a.data.len() - reach) / a.lda + 1 } else { 0 };
    while i0 < a.m {
        let rows = MR.min(a.m - i0);
        let a0 = a.data[i0 * a.lda..].as_ptr();
        let mut offs = [DROPPED; MR];
        out.offsets(i0, &mut offs[..rows]);
        let mut j0 = 0;
        let mut off = 0;
        while j0 < n {
            let width = if n - j0 > 16 { NR } else { 16 };
            let cols = width.min(n - j0);
            for (d, o) in dst.iter_mut().zip(&offs) {
                *d = match *o {
                    DROPPED => std::ptr::null_mut(),
                    // SAFETY: `gemm` checked that every row's `n` columns fit.
                    o => unsafe { base.add(o + j0) },
                };
            }
            let e = EpPtrs {
                bias: ep.bias.map_or(std::ptr::null(), |b| b[j0..].as_ptr()),
                scale: ep.scale.map_or(std::ptr::null(), |s| s[j0..].as_ptr()),
                act: ep.act,
                accumulate: ep.accumulate,
                cols,
            };
            let panel = w_panel(w, off, width);
            if rows == MR || i0 + MR <= readable_rows {
                // SAFETY: 12 rows of A are readable from `a0` (a full block, or
                // slack rows the caller's buffer holds); the panel has `k·width`
                // values; `acc` is 12 × 32.
                unsafe {
                    match width {
                        32 => kernel12_v2(a0, lda_bytes, tap_bytes.as_ptr(), tap_bytes.len(), w.seg_len, panel, acc.as_mut_ptr()),
                        _ => kernel12_v1(a0, lda_bytes, tap_bytes.as_ptr(), tap_bytes.len(), w.seg_len, panel, acc.as_mut_ptr()),
                    }
                    store_block(acc.as_ptr(), NR, rows, &dst[..rows], &e);
                }
            } else {
                macro_rules! dispatch {
                    ($($r:literal)*) => {
                        match (rows, width) {
                            $(($r, 32) => unsafe { block::<$r, 2>(a0, a.lda, a.taps, w.seg_len, panel, &e, &dst) },
                              ($r, 16) => unsafe { block::<$r, 1>(a0, a.lda, a.taps, w.seg_len, panel, &e, &dst) },)*
                            _ => unreachable!("rows {rows}, width {width}"),
                        }
                    };
                }
                dispatch!(1 2 3 4 5 6 7 8 9 10 11);
            }
            off += w.k * width;
            j0 += width;
        }
        i0 += rows;
    }
}

/// 12 rows × 16 columns in assembly (the accumulators must stay in registers):
/// `acc[r·32 + j] = Σ_t Σ_e a[r·lda + taps[t] + e]·b[(t·len + e)·16 + j]`.
///
/// # Safety
/// AVX-512F must be available; `a` must be readable for 12 rows at byte
/// stride `lda` plus every tap's `len` values, `taps` holds `ntaps ≥ 1` byte
/// offsets, `len ≥ 1`, `b` holds `ntaps·len·16` floats, `acc` 12 × 32.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn kernel12_v1(a: *const f32, lda: usize, taps: *const usize, ntaps: usize, len: usize, b: *const f32, acc: *mut f32) {
    // SAFETY: see the function's contract.
    unsafe {
        std::arch::asm!(
                "vpxord zmm0, zmm0, zmm0",
                "vpxord zmm1, zmm1, zmm1",
                "vpxord zmm2, zmm2, zmm2",
                "vpxord zmm3, zmm3, zmm3",
                "vpxord zmm4, zmm4, zmm4",
                "vpxord zmm5, zmm5, zmm5",
                "vpxord zmm6, zmm6, zmm6",
                "vpxord zmm7, zmm7, zmm7",
                "vpxord zmm8, zmm8, zmm8",
                "vpxord zmm9, zmm9, zmm9",
                "vpxord zmm10, zmm10, zmm10",
                "vpxord zmm11, zmm11, zmm11",
                "3:",
                "lea {l3}, [{l} + {l}*2]",
                "mov {a0}, {a}",
                "add {a0}, qword ptr [{tp}]",
                "lea {a3}, [{a0} + {l3}]",
                "lea {a6}, [{a3} + {l3}]",
                "lea {a9}, [{a6} + {l3}]",
                "mov {l3}, {len}",
                "2:",
                "vmovups zmm24, [{b}]",
                "vfmadd231ps zmm0, zmm24, dword ptr [{a0}]{{1to16}}",
                "vfmadd231ps zmm1, zmm24, dword ptr [{a0} + {l}]{{1to16}}",
                "vfmadd231ps zmm2, zmm24, dword ptr [{a0} + {l}*2]{{1to16}}",
                "vfmadd231ps zmm3, zmm24, dword ptr [{a3}]{{1to16}}",
                "vfmadd231ps zmm4, zmm24, dword ptr [{a3} + {l}]{{1to16}}",
                "vfmadd231ps zmm5, zmm24, dword ptr [{a3} + {l}*2]{{1to16}}",
                "vfmadd231ps zmm6, zmm24, dword ptr [{a6}]{{1to16}}",
                "vfmadd231ps zmm7, zmm24, dword ptr [{a6} + {l}]{{1to16}}",
                "vfmadd231ps zmm8, zmm24, dword ptr [{a6} + {l}*2]{{1to16}}",
                "vfmadd231ps zmm9, zmm24, dword ptr [{a9}]{{1to16}}",
                "vfmadd231ps zmm10, zmm24, dword ptr [{a9} + {l}]{{1to16}}",
                "vfmadd231ps zmm11, zmm24, dword ptr [{a9} + {l}*2]{{1to16}}",
                "add {a0}, 4",
                "add {a3}, 4",
                "add {a6}, 4",
                "add {a9}, 4",
                "add {b}, 64",
                "dec {l3}",
                "jnz 2b",
                "add {tp}, 8",
                "dec {nt}",
                "jnz 3b",
                "vmovups [{acc} + 0], zmm0",
                "vmovups [{acc} + 128], zmm1",
                "vmovups [{acc} + 256], zmm2",
                "vmovups [{acc} + 384], zmm3",
                "vmovups [{acc} + 512], zmm4",
                "vmovups [{acc} + 640], zmm5",
                "vmovups [{acc} + 768], zmm6",
                "vmovups [{acc} + 896], zmm7",
                "vmovups [{acc} + 1024], zmm8",
                "vmovups [{acc} + 1152], zmm9",
                "vmovups [{acc} + 1280], zmm10",
                "vmovups [{acc} + 1408], zmm11",
                a = in(reg) a, l = in(reg) lda, tp = inout(reg) taps => _, nt = inout(reg) ntaps => _,
                len = in(reg) len, b = inout(reg) b => _, acc = in(reg) acc,
                l3 = out(reg) _, a0 = out(reg) _, a3 = out(reg) _, a6 = out(reg) _, a9 = out(reg) _,
                out("zmm0") _, out("zmm1") _, out("zmm2") _, out("zmm3") _, out("zmm4") _, out("zmm5") _, out("zmm6") _, out("zmm7") _, out("zmm8") _, out("zmm9") _, out("zmm10") _, out("zmm11") _, out("zmm12") _, out("zmm13") _, out("zmm14") _, out("zmm15") _, out("zmm16") _, out("zmm17") _, out("zmm18") _, out("zmm19") _, out("zmm20") _, out("zmm21") _, out("zmm22") _, out("zmm23") _, out("zmm24") _,
                options(nostack),
        );
    }
}

/// 12 rows × 32 columns in assembly (the accumulators must stay in registers):
/// `acc[r·32 + j] = Σ_t Σ_e a[r·lda + taps[t] + e]·b[(t·len + e)·32 + j]`.
///
/// # Safety
/// AVX-512F must be available; `a` must be readable for 12 rows at byte
/// stride `lda` plus every tap's `len` values, `taps` holds `ntaps ≥ 1` byte
/// offsets, `len ≥ 1`, `b` holds `ntaps·len·32` floats, `acc` 12 × 32.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn kernel12_v2(a: *const f32, lda: usize, taps: *const usize, ntaps: usize, len: usize, b: *const f32, acc: *mut f32) {
    // SAFETY: see the function's contract.
    unsafe {
        std::arch::asm!(
                "vpxord zmm0, zmm0, zmm0",
                "vpxord zmm1, zmm1, zmm1",
                "vpxord zmm2, zmm2, zmm2",
                "vpxord zmm3, zmm3, zmm3",
                "vpxord zmm4, zmm4, zmm4",
                "vpxord zmm5, zmm5, zmm5",
                "vpxord zmm6, zmm6, zmm6",
                "vpxord zmm7, zmm7, zmm7",
                "vpxord zmm8, zmm8, zmm8",
                "vpxord zmm9, zmm9, zmm9",
                "vpxord zmm10, zmm10, zmm10",
                "vpxord zmm11, zmm11, zmm11",
                "vpxord zmm12, zmm12, zmm12",
                "vpxord zmm13, zmm13, zmm13",
                "vpxord zmm14, zmm14, zmm14",
                "vpxord zmm15, zmm15, zmm15",
                "vpxord zmm16, zmm16, zmm16",
                "vpxord zmm17, zmm17, zmm17",
                "vpxord zmm18, zmm18, zmm18",
                "vpxord zmm19, zmm19, zmm19",
                "vpxord zmm20, zmm20, zmm20",
                "vpxord zmm21, zmm21, zmm21",
                "vpxord zmm22, zmm22, zmm22",
                "vpxord zmm23, zmm23, zmm23",
                "3:",
                "lea {l3}, [{l} + {l}*2]",
                "mov {a0}, {a}",
                "add {a0}, qword ptr [{tp}]",
                "lea {a3}, [{a0} + {l3}]",
                "lea {a6}, [{a3} + {l3}]",
                "lea {a9}, [{a6} + {l3}]",
                "mov {l3}, {len}",
                "2:",
                "vmovups zmm24, [{b}]",
                "vmovups zmm25, [{b} + 64]",
                "vbroadcastss zmm26, dword ptr [{a0}]",
                "vfmadd231ps zmm0, zmm24, zmm26",
                "vfmadd231ps zmm1, zmm25, zmm26",
                "vbroadcastss zmm27, dword ptr [{a0} + {l}]",
                "vfmadd231ps zmm2, zmm24, zmm27",
                "vfmadd231ps zmm3, zmm25, zmm27",
                "vbroadcastss zmm26, dword ptr [{a0} + {l}*2]",
                "vfmadd231ps zmm4, zmm24, zmm26",
                "vfmadd231ps zmm5, zmm25, zmm26",
                "vbroadcastss zmm27, dword ptr [{a3}]",
                "vfmadd231ps zmm6, zmm24, zmm27",
                "vfmadd231ps zmm7, zmm25, zmm27",
                "vbroadcastss zmm26, dword ptr [{a3} + {l}]",
                "vfmadd231ps zmm8, zmm24, zmm26",
                "vfmadd231ps zmm9, zmm25, zmm26",
                "vbroadcastss zmm27, dword ptr [{a3} + {l}*2]",
                "vfmadd231ps zmm10, zmm24, zmm27",
                "vfmadd231ps zmm11, zmm25, zmm27",
                "vbroadcastss zmm26, dword ptr [{a6}]",
                "vfmadd231ps zmm12, zmm24, zmm26",
                "vfmadd231ps zmm13, zmm25, zmm26",
                "vbroadcastss zmm27, dword ptr [{a6} + {l}]",
                "vfmadd231ps zmm14, zmm24, zmm27",
                "vfmadd231ps zmm15, zmm25, zmm27",
                "vbroadcastss zmm26, dword ptr [{a6} + {l}*2]",
                "vfmadd231ps zmm16, zmm24, zmm26",
                "vfmadd231ps zmm17, zmm25, zmm26",
                "vbroadcastss zmm27, dword ptr [{a9}]",
                "vfmadd231ps zmm18, zmm24, zmm27",
                "vfmadd231ps zmm19, zmm25, zmm27",
                "vbroadcastss zmm26, dword ptr [{a9} + {l}]",
                "vfmadd231ps zmm20, zmm24, zmm26",
                "vfmadd231ps zmm21, zmm25, zmm26",
                "vbroadcastss zmm27, dword ptr [{a9} + {l}*2]",
                "vfmadd231ps zmm22, zmm24, zmm27",
                "vfmadd231ps zmm23, zmm25, zmm27",
                "add {a0}, 4",
                "add {a3}, 4",
                "add {a6}, 4",
                "add {a9}, 4",
                "add {b}, 128",
                "dec {l3}",
                "jnz 2b",
                "add {tp}, 8",
                "dec {nt}",
                "jnz 3b",
                "vmovups [{acc} + 0], zmm0",
                "vmovups [{acc} + 64], zmm1",
                "vmovups [{acc} + 128], zmm2",
                "vmovups [{acc} + 192], zmm3",
                "vmovups [{acc} + 256], zmm4",
                "vmovups [{acc} + 320], zmm5",
                "vmovups [{acc} + 384], zmm6",
                "vmovups [{acc} + 448], zmm7",
                "vmovups [{acc} + 512], zmm8",
                "vmovups [{acc} + 576], zmm9",
                "vmovups [{acc} + 640], zmm10",
                "vmovups [{acc} + 704], zmm11",
                "vmovups [{acc} + 768], zmm12",
                "vmovups [{acc} + 832], zmm13",
                "vmovups [{acc} + 896], zmm14",
                "vmovups [{acc} + 960], zmm15",
                "vmovups [{acc} + 1024], zmm16",
                "vmovups [{acc} + 1088], zmm17",
                "vmovups [{acc} + 1152], zmm18",
                "vmovups [{acc} + 1216], zmm19",
                "vmovups [{acc} + 1280], zmm20",
                "vmovups [{acc} + 1344], zmm21",
                "vmovups [{acc} + 1408], zmm22",
                "vmovups [{acc} + 1472], zmm23",
                a = in(reg) a, l = in(reg) lda, tp = inout(reg) taps => _, nt = inout(reg) ntaps => _,
                len = in(reg) len, b = inout(reg) b => _, acc = in(reg) acc,
                l3 = out(reg) _, a0 = out(reg) _, a3 = out(reg) _, a6 = out(reg) _, a9 = out(reg) _,
                out("zmm0") _, out("zmm1") _, out("zmm2") _, out("zmm3") _, out("zmm4") _, out("zmm5") _, out("zmm6") _, out("zmm7") _, out("zmm8") _, out("zmm9") _, out("zmm10") _, out("zmm11") _, out("zmm12") _, out("zmm13") _, out("zmm14") _, out("zmm15") _, out("zmm16") _, out("zmm17") _, out("zmm18") _, out("zmm19") _, out("zmm20") _, out("zmm21") _, out("zmm22") _, out("zmm23") _, out("zmm24") _, out("zmm25") _, out("zmm26") _, out("zmm27") _,
                options(nostack),
        );
    }
}

/// Not on x86-64: never called ([`super::isa::avx512_available`] is false).
///
/// # Safety
/// Never safe to call.
#[cfg(not(target_arch = "x86_64"))]
pub unsafe fn blocked(_a: Rows<f32>, _w: &PackedWeights, _out: Out, _ep: &Epilogue) {
    unreachable!("AVX-512 kernels exist only on x86-64")
}

/// The output buffer's first element.
pub(super) fn out_base(out: &mut Out) -> *mut f32 {
    out.buf().as_mut_ptr()
}

fn w_panel(w: &PackedWeights, off: usize, width: usize) -> *const f32 {
    w.panel(off, width).as_ptr()
}

/// The epilogue of one panel, as pointers to its first column.
pub(super) struct EpPtrs {
    /// Bias of the panel's first column, or null.
    pub bias: *const f32,
    /// Scale of the panel's first column, or null.
    pub scale: *const f32,
    /// Activation.
    pub act: Act,
    /// Add to the destination.
    pub accumulate: bool,
    /// Valid columns (≤ 32).
    pub cols: usize,
}

/// `R` rows × `16·V` columns: `c[r] = Σ_t Σ_e a[r·lda + taps[t] + e]·b[t·len + e]`,
/// then the epilogue into `dst[r]` (skipped where null).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,fma")]
#[inline]
unsafe fn block<const R: usize, const V: usize>(
    a: *const f32,
    lda: usize,
    taps: &[usize],
    len: usize,
    b: *const f32,
    ep: &EpPtrs,
    dst: &[*mut f32; MR],
) {
    let mut c = [[_mm512_setzero_ps(); V]; R];
    let mut bp = b;
    for &tap in taps {
        let at = unsafe { a.add(tap) };
        for e in 0..len {
            let mut bv = [_mm512_setzero_ps(); V];
            for (v, x) in bv.iter_mut().enumerate() {
                *x = unsafe { _mm512_loadu_ps(bp.add(16 * v)) };
            }
            bp = unsafe { bp.add(16 * V) };
            for (r, row) in c.iter_mut().enumerate() {
                let av = _mm512_set1_ps(unsafe { *at.add(r * lda + e) });
                for (x, &bb) in row.iter_mut().zip(&bv) {
                    *x = _mm512_fmadd_ps(av, bb, *x);
                }
            }
        }
    }
    for v in 0..V {
        let lo = 16 * v;
        if ep.cols <= lo {
            break;
        }
        let n = (ep.cols - lo).min(16);
        let mask: __mmask16 = if n == 16 { 0xffff } else { ((1u32 << n) - 1) as u16 };
        let bias = if ep.bias.is_null() { _mm512_setzero_ps() } else { unsafe { _mm512_maskz_loadu_ps(mask, ep.bias.add(lo)) } };
        let scale = if ep.scale.is_null() { None } else { Some(unsafe { _mm512_maskz_loadu_ps(mask, ep.scale.add(lo)) }) };
        for (r, row) in c.iter().enumerate() {
            let d = dst[r];
            if d.is_null() {
                continue;
            }
            let mut x = _mm512_add_ps(row[v], bias);
            x = unsafe { activate(x, ep.act) };
            if let Some(s) = scale {
                x = _mm512_mul_ps(x, s);
            }
            if ep.accumulate {
                x = _mm512_add_ps(x, unsafe { _mm512_maskz_loadu_ps(mask, d.add(lo)) });
            }
            unsafe { store16(d.add(lo), mask, x) };
        }
    }
}

/// Stores the `mask` lanes of `x` at `p` (a plain store for a full mask:
/// masked stores are slower even when every lane is set).
///
/// # Safety
/// AVX-512F; `p` writable for the masked lanes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn store16(p: *mut f32, mask: __mmask16, x: __m512) {
    if mask == 0xffff {
        unsafe { _mm512_storeu_ps(p, x) }
    } else {
        unsafe { _mm512_mask_storeu_ps(p, mask, x) }
    }
}

/// The epilogue's activation on 16 lanes.
///
/// # Safety
/// AVX-512F must be available.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,fma")]
#[inline]
pub(super) unsafe fn activate(x: __m512, act: Act) -> __m512 {
    match act {
        Act::Identity => x,
        Act::Relu => _mm512_max_ps(x, _mm512_setzero_ps()),
        Act::Gelu => {
            let mut t = [0.0f32; 16];
            unsafe { _mm512_storeu_ps(t.as_mut_ptr(), x) };
            for v in t.iter_mut() {
                *v = super::math::gelu(*v);
            }
            unsafe { _mm512_loadu_ps(t.as_ptr()) }
        }
    }
}

/// Applies the epilogue to a `rows × cols` block of f32 accumulators
/// (`acc[r·stride + j]`, e.g. AMX tile output) and stores it through `dst`.
///
/// # Safety
/// AVX-512 must be available; `acc` holds `rows·stride` values with
/// `cols ≤ 32 ≤ stride`; each non-null `dst[r]` points at `cols` writable floats.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,fma")]
pub(super) unsafe fn store_block(acc: *const f32, stride: usize, rows: usize, dst: &[*mut f32], ep: &EpPtrs) {
    for v in 0..2 {
        let lo = 16 * v;
        if ep.cols <= lo {
            break;
        }
        let n = (ep.cols - lo).min(16);
        let mask: __mmask16 = if n == 16 { 0xffff } else { ((1u32 << n) - 1) as u16 };
        let bias = if ep.bias.is_null() { _mm512_setzero_ps() } else { unsafe { _mm512_maskz_loadu_ps(mask, ep.bias.add(lo)) } };
        let scale = if ep.scale.is_null() { None } else { Some(unsafe { _mm512_maskz_loadu_ps(mask, ep.scale.add(lo)) }) };
        for (r, &d) in dst.iter().enumerate().take(rows) {
            if d.is_null() {
                continue;
            }
            let mut x = _mm512_add_ps(unsafe { _mm512_loadu_ps(acc.add(r * stride + lo)) }, bias);
            x = unsafe { activate(x, ep.act) };
            if let Some(s) = scale {
                x = _mm512_mul_ps(x, s);
            }
            if ep.accumulate {
                x = _mm512_add_ps(x, unsafe { _mm512_maskz_loadu_ps(mask, d.add(lo)) });
            }
            unsafe { store16(d.add(lo), mask, x) };
        }
    }
}
