//! CPU kernels of the hand-written actor-critic ([`super::mlp`]): a small GEMM,
//! `exp`, and the trunk activations, with AVX-512 and AVX2 + FMA paths chosen at
//! run time and a portable fallback.
//!
//! Invariant (what the bitwise tests rely on): every routine computes each output
//! element with the same sequence of IEEE-754 operations whatever the path, the
//! matrix sizes, and where the element sits in a register block or a tail:
//! - a GEMM element is the fused multiply-add chain `c ← fma(a_ik, b_kj, c)` over
//!   `k = 0, 1, …, K−1` in order, starting from its initial value (0, the bias, or
//!   what `C` held);
//! - [`exp`] is one range reduction and polynomial evaluated with fused multiply-adds
//!   (vector code is the same scalar code, vectorised by the compiler without
//!   reassociation).
//!
//! So a row's result does not depend on the batch it is in, on the thread that
//! computed it, or on the machine (the portable path uses `f32::mul_add`, which is
//! exact everywhere but slow on x86-64 CPUs without FMA, i.e. before 2013).

use std::sync::OnceLock;

/// The instruction set a kernel runs with; only [`Isa::detect`] and
/// [`Isa::available`] construct the SIMD variants, after checking the CPU.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Isa {
    /// AVX-512F (16-lane vectors) with AVX2 and FMA.
    Avx512,
    /// AVX2 with FMA (8-lane vectors).
    Avx2,
    /// Plain Rust (`f32::mul_add`), any CPU.
    Portable,
}

impl Isa {
    /// The fastest instruction set this CPU supports (detected once).
    pub(crate) fn detect() -> Isa {
        static ISA: OnceLock<Isa> = OnceLock::new();
        *ISA.get_or_init(|| *Self::available().first().expect("the portable path is always available"))
    }

    /// Every instruction set this CPU supports, fastest first.
    pub(crate) fn available() -> Vec<Isa> {
        let mut isas = Vec::new();
        #[cfg(target_arch = "x86_64")]
        {
            let fma = is_x86_feature_detected!("fma") && is_x86_feature_detected!("avx2");
            if fma && is_x86_feature_detected!("avx512f") {
                isas.push(Isa::Avx512);
            }
            if fma {
                isas.push(Isa::Avx2);
            }
        }
        isas.push(Isa::Portable);
        isas
    }
}

/// Generates `pub(crate) fn $name(isa, args…)` that runs the `#[inline(always)]`
/// generic `$body` compiled for the chosen instruction set (so `f32::mul_add`
/// becomes a vector FMA and the loops vectorise).
macro_rules! multiversion {
    ($(#[$meta:meta])* fn $name:ident($($arg:ident : $ty:ty),* $(,)?) $(-> $ret:ty)? => $body:path) => {
        $(#[$meta])*
        pub(crate) fn $name(isa: $crate::ppo::kernels::Isa, $($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn v512($($arg: $ty),*) $(-> $ret)? {
                    $body($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn v256($($arg: $ty),*) $(-> $ret)? {
                    $body($($arg),*)
                }
                match isa {
                    // SAFETY: `Isa::Avx512` / `Isa::Avx2` exist only when the CPU has those features.
                    $crate::ppo::kernels::Isa::Avx512 => return unsafe { v512($($arg),*) },
                    $crate::ppo::kernels::Isa::Avx2 => return unsafe { v256($($arg),*) },
                    $crate::ppo::kernels::Isa::Portable => {}
                }
            }
            let _ = isa;
            $body($($arg),*)
        }
    };
}
pub(crate) use multiversion;

/// Initial value of the GEMM accumulators.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Init<'a> {
    /// `C ← A·B`.
    Zero,
    /// `C ← C + A·B`.
    Accumulate,
    /// `C ← 1·bᵀ + A·B`: every row starts from `bias[..n]`.
    Row(&'a [f32]),
}

/// A row-major or transposed operand: element `(i, k)` is `data[i·rs + k·cs]`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Strided<'a> {
    /// The elements.
    pub data: &'a [f32],
    /// Step between rows `i`.
    pub rs: usize,
    /// Step between columns `k`.
    pub cs: usize,
}

impl<'a> Strided<'a> {
    /// A row-major `[rows, ld]` matrix.
    pub(crate) fn rows(data: &'a [f32], ld: usize) -> Self {
        Self { data, rs: ld, cs: 1 }
    }

    /// The transpose of a row-major `[k, ld]` matrix: element `(i, k)` is `data[k·ld + i]`.
    pub(crate) fn transposed(data: &'a [f32], ld: usize) -> Self {
        Self { data, rs: 1, cs: ld }
    }
}

/// `C[m×n] ← init + A[m×k]·B[k×n]` with `B(k, j) = b[k·ldb + j]`, `C(i, j) = c[i·ldc + j]`;
/// each element is the in-order FMA chain of the module invariant.
///
/// # Panics
/// If an operand is too short for the given sizes and strides.
#[allow(clippy::too_many_arguments)]
pub(crate) fn gemm(isa: Isa, m: usize, n: usize, k: usize, a: Strided<'_>, b: &[f32], ldb: usize, c: &mut [f32], ldc: usize, init: Init<'_>) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(n <= ldc && c.len() >= (m - 1) * ldc + n, "gemm: C too short");
    if k > 0 {
        assert!(a.data.len() > (m - 1) * a.rs + (k - 1) * a.cs, "gemm: A too short");
        assert!(n <= ldb && b.len() >= (k - 1) * ldb + n, "gemm: B too short");
    }
    if let Init::Row(bias) = init {
        assert!(bias.len() >= n, "gemm: bias too short");
    }
    match isa {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: sizes checked above; `Isa::Avx512` exists only on CPUs with AVX-512F.
        Isa::Avx512 => unsafe { avx512::gemm(m, n, k, a, b, ldb, c, ldc, init) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above, for AVX2 + FMA.
        Isa::Avx2 => unsafe { avx2::gemm(m, n, k, a, b, ldb, c, ldc, init) },
        _ => portable_gemm(m, n, k, a, b, ldb, c, ldc, init),
    }
}

#[allow(clippy::too_many_arguments)]
fn portable_gemm(m: usize, n: usize, k: usize, a: Strided<'_>, b: &[f32], ldb: usize, c: &mut [f32], ldc: usize, init: Init<'_>) {
    for i in 0..m {
        let row = &mut c[i * ldc..i * ldc + n];
        match init {
            Init::Zero => row.fill(0.0),
            Init::Accumulate => {}
            Init::Row(bias) => row.copy_from_slice(&bias[..n]),
        }
        for kk in 0..k {
            let aik = a.data[i * a.rs + kk * a.cs];
            for (cj, &bj) in row.iter_mut().zip(&b[kk * ldb..kk * ldb + n]) {
                *cj = aik.mul_add(bj, *cj);
            }
        }
    }
}

/// Expands `$f::<MR, NV>($arg)` for the runtime `(mr, nv)`, `mr ∈ 1..=6`, `nv` one of the listed.
#[cfg(target_arch = "x86_64")]
macro_rules! dispatch_block {
    ($mr:expr, $nv:expr, $f:ident, $arg:expr, [$($nvs:literal),*]) => {
        match $mr {
            6 => dispatch_block!(@nv 6, $nv, $f, $arg, [$($nvs),*]),
            5 => dispatch_block!(@nv 5, $nv, $f, $arg, [$($nvs),*]),
            4 => dispatch_block!(@nv 4, $nv, $f, $arg, [$($nvs),*]),
            3 => dispatch_block!(@nv 3, $nv, $f, $arg, [$($nvs),*]),
            2 => dispatch_block!(@nv 2, $nv, $f, $arg, [$($nvs),*]),
            _ => dispatch_block!(@nv 1, $nv, $f, $arg, [$($nvs),*]),
        }
    };
    (@nv $mr:literal, $nv:expr, $f:ident, $arg:expr, [$($nvs:literal),*]) => {
        match $nv {
            $($nvs => $f::<$mr, $nvs>($arg),)*
            _ => unreachable!(),
        }
    };
}

/// Rows per register block of the SIMD kernels.
#[cfg(target_arch = "x86_64")]
const MR: usize = 6;

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    use super::{Init, MR, Strided};

    /// Columns per register block: 4 vectors of 16.
    const NR: usize = 64;

    /// See [`super::gemm`]; the caller has checked the sizes.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn gemm(m: usize, n: usize, k: usize, a: Strided<'_>, b: &[f32], ldb: usize, c: &mut [f32], ldc: usize, init: Init<'_>) {
        let (ap, bp, cp) = (a.data.as_ptr(), b.as_ptr(), c.as_mut_ptr());
        let (kind, bias) = match init {
            Init::Zero => (0u8, std::ptr::null()),
            Init::Accumulate => (1, std::ptr::null()),
            Init::Row(bias) => (2, bias.as_ptr()),
        };
        let mut j0 = 0;
        while j0 < n {
            let w = (n - j0).min(NR);
            let nv = w.div_ceil(16);
            let last = w - (nv - 1) * 16;
            let mask: __mmask16 = if last == 16 { 0xffff } else { (1u16 << last) - 1 };
            let mut i0 = 0;
            while i0 < m {
                let mr = (m - i0).min(MR);
                // SAFETY: every pointer stays inside the operands checked by `super::gemm`.
                unsafe {
                    let bias_j = if bias.is_null() { bias } else { bias.add(j0) };
                    let args = Block {
                        k,
                        a: ap.add(i0 * a.rs),
                        a_rs: a.rs,
                        a_cs: a.cs,
                        b: bp.add(j0),
                        ldb,
                        c: cp.add(i0 * ldc + j0),
                        ldc,
                        mask,
                        kind,
                        bias: bias_j,
                    };
                    dispatch_block!(mr, nv, block, &args, [1, 2, 3, 4]);
                }
                i0 += mr;
            }
            j0 += NR;
        }
    }

    struct Block {
        k: usize,
        a: *const f32,
        a_rs: usize,
        a_cs: usize,
        b: *const f32,
        ldb: usize,
        c: *mut f32,
        ldc: usize,
        /// Lanes of the last vector.
        mask: __mmask16,
        /// 0 zero, 1 accumulate, 2 bias row.
        kind: u8,
        bias: *const f32,
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn load<const NV: usize>(p: *const f32, v: usize, mask: __mmask16) -> __m512 {
        // SAFETY: the caller passes a pointer valid for the masked lanes.
        unsafe { if v + 1 < NV { _mm512_loadu_ps(p.add(16 * v)) } else { _mm512_maskz_loadu_ps(mask, p.add(16 * v)) } }
    }

    /// One `MR_×(16·NV)` block of `C`, accumulators in registers over the whole `k` loop.
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn block<const MR_: usize, const NV: usize>(p: &Block) {
        // SAFETY: pointers are inside the operands (see `gemm`); masked lanes are not touched.
        unsafe {
            let mut acc = [[_mm512_setzero_ps(); NV]; MR_];
            match p.kind {
                1 => {
                    for (i, row) in acc.iter_mut().enumerate() {
                        for (v, x) in row.iter_mut().enumerate() {
                            *x = load::<NV>(p.c.add(i * p.ldc), v, p.mask);
                        }
                    }
                }
                2 => {
                    for row in acc.iter_mut() {
                        for (v, x) in row.iter_mut().enumerate() {
                            *x = load::<NV>(p.bias, v, p.mask);
                        }
                    }
                }
                _ => {}
            }
            for kk in 0..p.k {
                let brow = p.b.add(kk * p.ldb);
                let mut bv = [_mm512_setzero_ps(); NV];
                for (v, x) in bv.iter_mut().enumerate() {
                    *x = load::<NV>(brow, v, p.mask);
                }
                let acol = p.a.add(kk * p.a_cs);
                for (i, row) in acc.iter_mut().enumerate() {
                    let ai = _mm512_set1_ps(*acol.add(i * p.a_rs));
                    for (x, &bx) in row.iter_mut().zip(&bv) {
                        *x = _mm512_fmadd_ps(ai, bx, *x);
                    }
                }
            }
            for (i, row) in acc.iter().enumerate() {
                let crow = p.c.add(i * p.ldc);
                for (v, &x) in row.iter().enumerate() {
                    if v + 1 < NV {
                        _mm512_storeu_ps(crow.add(16 * v), x);
                    } else {
                        _mm512_mask_storeu_ps(crow.add(16 * v), p.mask, x);
                    }
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{Init, MR, Strided};

    /// Columns per register block: 2 vectors of 8.
    const NR: usize = 16;

    /// See [`super::gemm`]; the caller has checked the sizes.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn gemm(m: usize, n: usize, k: usize, a: Strided<'_>, b: &[f32], ldb: usize, c: &mut [f32], ldc: usize, init: Init<'_>) {
        let (ap, bp, cp) = (a.data.as_ptr(), b.as_ptr(), c.as_mut_ptr());
        let (kind, bias) = match init {
            Init::Zero => (0u8, std::ptr::null()),
            Init::Accumulate => (1, std::ptr::null()),
            Init::Row(bias) => (2, bias.as_ptr()),
        };
        let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let mut j0 = 0;
        while j0 < n {
            let w = (n - j0).min(NR);
            let nv = w.div_ceil(8);
            let last = (w - (nv - 1) * 8) as i32;
            let mask = _mm256_cmpgt_epi32(_mm256_set1_epi32(last), lanes);
            let mut i0 = 0;
            while i0 < m {
                let mr = (m - i0).min(MR);
                // SAFETY: every pointer stays inside the operands checked by `super::gemm`.
                unsafe {
                    let bias_j = if bias.is_null() { bias } else { bias.add(j0) };
                    let args = Block {
                        k,
                        a: ap.add(i0 * a.rs),
                        a_rs: a.rs,
                        a_cs: a.cs,
                        b: bp.add(j0),
                        ldb,
                        c: cp.add(i0 * ldc + j0),
                        ldc,
                        mask,
                        kind,
                        bias: bias_j,
                    };
                    dispatch_block!(mr, nv, block, &args, [1, 2]);
                }
                i0 += mr;
            }
            j0 += NR;
        }
    }

    struct Block {
        k: usize,
        a: *const f32,
        a_rs: usize,
        a_cs: usize,
        b: *const f32,
        ldb: usize,
        c: *mut f32,
        ldc: usize,
        /// Lanes of the last vector (all bits set = active).
        mask: __m256i,
        /// 0 zero, 1 accumulate, 2 bias row.
        kind: u8,
        bias: *const f32,
    }

    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn load<const NV: usize>(p: *const f32, v: usize, mask: __m256i) -> __m256 {
        // SAFETY: the caller passes a pointer valid for the masked lanes.
        unsafe { if v + 1 < NV { _mm256_loadu_ps(p.add(8 * v)) } else { _mm256_maskload_ps(p.add(8 * v), mask) } }
    }

    /// One `MR_×(8·NV)` block of `C`, accumulators in registers over the whole `k` loop.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn block<const MR_: usize, const NV: usize>(p: &Block) {
        // SAFETY: pointers are inside the operands (see `gemm`); masked lanes are not touched.
        unsafe {
            let mut acc = [[_mm256_setzero_ps(); NV]; MR_];
            match p.kind {
                1 => {
                    for (i, row) in acc.iter_mut().enumerate() {
                        for (v, x) in row.iter_mut().enumerate() {
                            *x = load::<NV>(p.c.add(i * p.ldc), v, p.mask);
                        }
                    }
                }
                2 => {
                    for row in acc.iter_mut() {
                        for (v, x) in row.iter_mut().enumerate() {
                            *x = load::<NV>(p.bias, v, p.mask);
                        }
                    }
                }
                _ => {}
            }
            for kk in 0..p.k {
                let brow = p.b.add(kk * p.ldb);
                let mut bv = [_mm256_setzero_ps(); NV];
                for (v, x) in bv.iter_mut().enumerate() {
                    *x = load::<NV>(brow, v, p.mask);
                }
                let acol = p.a.add(kk * p.a_cs);
                for (i, row) in acc.iter_mut().enumerate() {
                    let ai = _mm256_set1_ps(*acol.add(i * p.a_rs));
                    for (x, &bx) in row.iter_mut().zip(&bv) {
                        *x = _mm256_fmadd_ps(ai, bx, *x);
                    }
                }
            }
            for (i, row) in acc.iter().enumerate() {
                let crow = p.c.add(i * p.ldc);
                for (v, &x) in row.iter().enumerate() {
                    if v + 1 < NV {
                        _mm256_storeu_ps(crow.add(8 * v), x);
                    } else {
                        _mm256_maskstore_ps(crow.add(8 * v), p.mask, x);
                    }
                }
            }
        }
    }
}

/// Lower clamp of [`exp`]'s argument: `exp(−87.336) ≈ 1.18·10⁻³⁸`, the smallest normal power of 2 it reaches.
const EXP_LO: f32 = -87.336_55;
/// Upper clamp of [`exp`]'s argument (`exp(88.376) ≈ 2.4·10³⁸ < f32::MAX`).
const EXP_HI: f32 = 88.376_26;

/// `eˣ` (Cephes `expf`: `x = n·ln 2 + r`, degree-7 polynomial in `r`, scaled by `2ⁿ`),
/// ≤ 2 ulp from the true value on `[−87.3, 88.3]`; arguments outside are clamped
/// (so it never returns 0 or ∞); NaN gives NaN. Every path computes it with the
/// same operations (module invariant).
#[inline(always)]
pub(crate) fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let xc = if x < EXP_LO {
        EXP_LO
    } else if x > EXP_HI {
        EXP_HI
    } else {
        x
    };
    // n = round_ties_even(x·log₂e) by the 1.5·2²³ shift (|x·log₂e| < 2²²: the addition
    // rounds to an integer, ties to even); the shifted value's low bits are n itself,
    // so 2ⁿ is built with integer ops only (a saturating `as i32` does not vectorise).
    const SHIFT: f32 = 12_582_912.0;
    let j = (xc * LOG2E + SHIFT).min(SHIFT + 127.0);
    let n = j - SHIFT;
    let r = n.mul_add(-LN2_HI, xc);
    let r = n.mul_add(-LN2_LO, r);
    let mut p = 1.987_569_1e-4f32;
    p = p.mul_add(r, 1.398_199_9e-3);
    p = p.mul_add(r, 8.333_452e-3);
    p = p.mul_add(r, 4.166_579_6e-2);
    p = p.mul_add(r, 1.666_666_5e-1);
    p = p.mul_add(r, 5.000_000_1e-1);
    let y = p.mul_add(r * r, r) + 1.0;
    // n ∈ [−126, 127], so n + 127 ∈ [1, 254] is a normal biased exponent; the bits of
    // j are those of 1.5·2²³ plus n, whose high bits the shift by 23 drops.
    let scale = f32::from_bits(j.to_bits().wrapping_add(127) << 23);
    y * scale
}

/// `elu(x) = x` for `x > 0`, `eˣ − 1` otherwise, and its derivative `elu'(x) = e^{min(x, 0)}`
/// (1 for `x > 0`), from one [`exp`]; NaN propagates.
#[inline(always)]
pub(crate) fn elu(x: f32) -> (f32, f32) {
    let e = exp(if x > 0.0 { 0.0 } else { x });
    (if x > 0.0 { x } else { e - 1.0 }, e)
}

#[inline(always)]
fn elu_slice(z: &mut [f32], d: &mut [f32]) {
    for (zi, di) in z.iter_mut().zip(d.iter_mut()) {
        (*zi, *di) = elu(*zi);
    }
}

#[inline(always)]
fn relu_slice(z: &mut [f32], d: &mut [f32]) {
    for (zi, di) in z.iter_mut().zip(d.iter_mut()) {
        let x = *zi;
        *di = if x > 0.0 { 1.0 } else { 0.0 };
        *zi = if x < 0.0 { 0.0 } else { x };
    }
}

#[inline(always)]
fn tanh_slice(z: &mut [f32], d: &mut [f32]) {
    for (zi, di) in z.iter_mut().zip(d.iter_mut()) {
        let t = zi.tanh();
        *zi = t;
        *di = 1.0 - t * t;
    }
}

multiversion! {
    /// `z ← elu(z)`, `d ← elu'(z)` elementwise ([`elu`]).
    fn elu_in_place(z: &mut [f32], d: &mut [f32]) => elu_slice
}
multiversion! {
    /// `z ← relu(z)`, `d ← [z > 0]` elementwise.
    fn relu_in_place(z: &mut [f32], d: &mut [f32]) => relu_slice
}
multiversion! {
    /// `z ← tanh(z)` (the standard library's), `d ← 1 − tanh²(z)` elementwise.
    fn tanh_in_place(z: &mut [f32], d: &mut [f32]) => tanh_slice
}

#[inline(always)]
fn mul_slice(x: &mut [f32], y: &[f32]) {
    for (xi, &yi) in x.iter_mut().zip(y) {
        *xi *= yi;
    }
}

multiversion! {
    /// `x ← x ⊙ y` elementwise.
    fn mul_in_place(x: &mut [f32], y: &[f32]) => mul_slice
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn naive(m: usize, n: usize, k: usize, a: Strided<'_>, b: &[f32], ldb: usize, c0: &[f32], ldc: usize, init: Init<'_>) -> Vec<f32> {
        let mut c = c0.to_vec();
        for i in 0..m {
            for j in 0..n {
                let mut acc = match init {
                    Init::Zero => 0.0,
                    Init::Accumulate => c0[i * ldc + j],
                    Init::Row(bias) => bias[j],
                };
                for kk in 0..k {
                    acc = a.data[i * a.rs + kk * a.cs].mul_add(b[kk * ldb + j], acc);
                }
                c[i * ldc + j] = acc;
            }
        }
        c
    }

    #[test]
    fn gemm_is_the_in_order_fma_chain_on_every_path_size_and_layout() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut v = |n: usize| (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect::<Vec<_>>();
        for &(m, n, k) in &[(1, 1, 1), (7, 4, 64), (13, 67, 5), (6, 64, 132), (96, 128, 4), (5, 17, 0), (20, 130, 33)] {
            for transposed in [false, true] {
                let (ldb, ldc) = (n + 3, n + 1);
                let a_data = v(m * k + 8);
                let a = if transposed { Strided::transposed(&a_data, m) } else { Strided::rows(&a_data, k) };
                let b = v(k.max(1) * ldb);
                let bias = v(n);
                let c0 = v(m * ldc);
                for init in [Init::Zero, Init::Accumulate, Init::Row(&bias)] {
                    let want = naive(m, n, k, a, &b, ldb, &c0, ldc, init);
                    for isa in Isa::available() {
                        let mut c = c0.clone();
                        gemm(isa, m, n, k, a, &b, ldb, &mut c, ldc, init);
                        assert!(
                            c.iter().zip(&want).all(|(x, y)| x.to_bits() == y.to_bits()),
                            "{isa:?} m={m} n={n} k={k} transposed={transposed} {init:?}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn exp_is_accurate_and_identical_on_every_path() {
        let mut xs: Vec<f32> = (-2000..=2000).map(|i| i as f32 * 0.0443).collect();
        xs.extend([0.0, -0.0, 1e-30, -1e-30, 88.0, -87.0, 100.0, -100.0, f32::INFINITY, f32::NEG_INFINITY]);
        for &x in &xs {
            let y = exp(x) as f64;
            let want = (x.clamp(EXP_LO, EXP_HI) as f64).exp();
            assert!(((y - want) / want).abs() < 3e-7, "exp({x}) = {y}, want {want}");
        }
        assert!(exp(f32::NAN).is_nan());
        assert_eq!(exp(0.0), 1.0);
        // ELU: exact identity for x > 0, derivative e^min(x,0), and the SIMD paths equal the scalar one.
        let mut want_z = xs.clone();
        let mut want_d = vec![0.0; xs.len()];
        for (z, d) in want_z.iter_mut().zip(&mut want_d) {
            (*z, *d) = elu(*z);
        }
        for &x in &xs {
            let (z, d) = elu(x);
            if x > 0.0 {
                assert_eq!((z, d), (x, 1.0));
            } else {
                assert!((z as f64 - ((x as f64).max(EXP_LO as f64).exp() - 1.0)).abs() < 1e-6, "elu({x}) = {z}");
            }
        }
        for isa in Isa::available() {
            let mut z = xs.clone();
            let mut d = vec![0.0; xs.len()];
            elu_in_place(isa, &mut z, &mut d);
            assert!(z.iter().zip(&want_z).all(|(a, b)| a.to_bits() == b.to_bits()), "{isa:?}");
            assert!(d.iter().zip(&want_d).all(|(a, b)| a.to_bits() == b.to_bits()), "{isa:?}");
        }
    }
}
