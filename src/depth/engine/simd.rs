//! Hand-vectorised AVX-512 versions of the hottest [`super::ops`]
//! (LayerNorm, attention, bilinear resize) for widths that are multiples of
//! 16, where the compiler's own vectorisation falls short (float reductions
//! it may not reorder, accumulators it keeps in memory). Each computes what
//! its `ops` twin computes, up to the order of floating-point sums (tested
//! against them in `ops::tests`).

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

use super::math;

/// [`super::ops::layer_norm`] for `d % 16 == 0`: sums in 16 lanes.
///
/// # Safety
/// AVX-512F must be available; the slices hold `rows` rows at their strides.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
#[allow(clippy::too_many_arguments)]
pub unsafe fn layer_norm(x: &[f32], sx: usize, rows: usize, d: usize, gamma: &[f32], beta: &[f32], eps: f32, y: &mut [f32], sy: usize) {
    assert!(d % 16 == 0, "layer_norm: d is a multiple of 16");
    let inv_d = 1.0 / d as f32;
    for r in 0..rows {
        let xr = &x[r * sx..r * sx + d];
        let yr = &mut y[r * sy..r * sy + d];
        let mut s = _mm512_setzero_ps();
        for c in xr.chunks_exact(16) {
            s = _mm512_add_ps(s, unsafe { _mm512_loadu_ps(c.as_ptr()) });
        }
        let mean = _mm512_reduce_add_ps(s) * inv_d;
        let m = _mm512_set1_ps(mean);
        let mut v = _mm512_setzero_ps();
        for c in xr.chunks_exact(16) {
            let t = _mm512_sub_ps(unsafe { _mm512_loadu_ps(c.as_ptr()) }, m);
            v = _mm512_fmadd_ps(t, t, v);
        }
        let var = _mm512_reduce_add_ps(v) * inv_d;
        let inv = _mm512_set1_ps(1.0 / (var + eps).sqrt());
        for (k, o) in yr.chunks_exact_mut(16).enumerate() {
            let t = _mm512_sub_ps(unsafe { _mm512_loadu_ps(xr.as_ptr().add(16 * k)) }, m);
            let g = unsafe { _mm512_loadu_ps(gamma.as_ptr().add(16 * k)) };
            let b = unsafe { _mm512_loadu_ps(beta.as_ptr().add(16 * k)) };
            unsafe { _mm512_storeu_ps(o.as_mut_ptr(), _mm512_fmadd_ps(_mm512_mul_ps(t, inv), g, b)) };
        }
    }
}

/// Most 16-lane score vectors per query row [`attention`] keeps in registers (T ≤ 128).
pub const MAX_SCORE_VECTORS: usize = 8;

/// Most 16-lane vectors of a head (`d_h ≤ 128`).
pub const MAX_HEAD_VECTORS: usize = 8;

/// [`super::ops::attention`] for `d_h % 16 == 0`, `d_h ≤ 16·MAX_HEAD_VECTORS`
/// and `t ≤ 16·MAX_SCORE_VECTORS`: a query row's scores and output stay in
/// registers (the vector counts are compile-time constants); `kt` is `Kᵀ`
/// scratch `[d_h][t₁₆]`.
///
/// # Safety
/// AVX-512F must be available; the shapes as stated.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
#[allow(clippy::too_many_arguments)]
pub unsafe fn attention(qkv: &[f32], b: usize, t: usize, d: usize, heads: usize, out: &mut [f32], kt: &mut Vec<f32>) {
    let dh = d / heads;
    let (nv, dv) = (t.div_ceil(16), dh / 16);
    macro_rules! dispatch {
        ($($n:literal)*) => {
            match (nv, dv) {
                $(($n, 1) => unsafe { attention_nv::<$n, 1>(qkv, b, t, d, heads, out, kt) },
                  ($n, 2) => unsafe { attention_nv::<$n, 2>(qkv, b, t, d, heads, out, kt) },
                  ($n, 4) => unsafe { attention_nv::<$n, 4>(qkv, b, t, d, heads, out, kt) },
                  ($n, 8) => unsafe { attention_nv::<$n, 8>(qkv, b, t, d, heads, out, kt) },)*
                _ => unsafe { attention_any(qkv, b, t, d, heads, out, kt) },
            }
        };
    }
    dispatch!(1 2 3 4 5 6 7 8);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn attention_nv<const NV: usize, const DV: usize>(qkv: &[f32], b: usize, t: usize, d: usize, heads: usize, out: &mut [f32], kt: &mut Vec<f32>) {
    let dh = d / heads;
    let tp = 16 * NV;
    assert!(dh == 16 * DV && t <= tp, "attention: head width and token count fit the kernel");
    let scale = 1.0 / (dh as f32).sqrt();
    super::ops::grow(kt, dh * tp);
    let row = 3 * d;
    for img in 0..b {
        let rows = &qkv[img * t * row..(img + 1) * t * row];
        for h in 0..heads {
            for e in 0..dh {
                let dst = &mut kt[e * tp..(e + 1) * tp];
                for (j, o) in dst.iter_mut().enumerate() {
                    *o = if j < t { rows[j * row + d + h * dh + e] } else { 0.0 };
                }
            }
            // Two query rows at a time: twice the independent FMA chains, and
            // every K and V vector loaded once for both (an odd last row is
            // computed with itself and stored once).
            let mut i = 0;
            while i < t {
                let i1 = if i + 1 < t { i + 1 } else { i };
                // SAFETY: every pointer stays inside `rows`, `kt` and `out` (shapes as documented).
                unsafe { query_pair::<NV, DV>(rows.as_ptr(), row, d, h * dh, t, i, i1, kt.as_ptr(), scale, out.as_mut_ptr().add(img * t * d)) };
                i += 2;
            }
        }
    }
}

/// Softmax attention of query rows `i0` and `i1` of one image and head
/// (`off` = the head's first column), into `out` rows `i0`, `i1` (once when equal).
///
/// # Safety
/// AVX-512F; `rows` holds the image's `t` rows of `row` floats, `kt` the
/// head's `Kᵀ [d_h][16·NV]`, `out` the image's `t` rows of `d`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
#[inline]
#[allow(clippy::too_many_arguments)]
unsafe fn query_pair<const NV: usize, const DV: usize>(
    rows: *const f32,
    row: usize,
    d: usize,
    off: usize,
    t: usize,
    i0: usize,
    i1: usize,
    kt: *const f32,
    scale: f32,
    out: *mut f32,
) {
    let tp = 16 * NV;
    let dh = 16 * DV;
    let tail: __mmask16 = if t % 16 == 0 { 0xffff } else { ((1u32 << (t % 16)) - 1) as u16 };
    unsafe {
        let (q0, q1) = (rows.add(i0 * row + off), rows.add(i1 * row + off));
        let mut s0 = [_mm512_setzero_ps(); NV];
        let mut s1 = [_mm512_setzero_ps(); NV];
        for e in 0..dh {
            let a = _mm512_set1_ps(*q0.add(e) * scale);
            let c = _mm512_set1_ps(*q1.add(e) * scale);
            let kr = kt.add(e * tp);
            for v in 0..NV {
                let k = _mm512_loadu_ps(kr.add(16 * v));
                s0[v] = _mm512_fmadd_ps(a, k, s0[v]);
                s1[v] = _mm512_fmadd_ps(c, k, s1[v]);
            }
        }
        let ninf = _mm512_set1_ps(f32::NEG_INFINITY);
        s0[NV - 1] = _mm512_mask_blend_ps(tail, ninf, s0[NV - 1]);
        s1[NV - 1] = _mm512_mask_blend_ps(tail, ninf, s1[NV - 1]);
        let probs = |s: &[__m512; NV], p: &mut [f32; 16 * MAX_SCORE_VECTORS]| -> f32 {
            let mut mx = s[0];
            for x in &s[1..] {
                mx = _mm512_max_ps(mx, *x);
            }
            let m = _mm512_set1_ps(_mm512_reduce_max_ps(mx));
            for (v, x) in s.iter().enumerate() {
                _mm512_storeu_ps(p.as_mut_ptr().add(16 * v), _mm512_sub_ps(*x, m));
            }
            for x in p[..tp].iter_mut() {
                *x = math::exp(*x);
            }
            1.0 / p[..t].iter().sum::<f32>()
        };
        let mut p0 = [0.0f32; 16 * MAX_SCORE_VECTORS];
        let mut p1 = [0.0f32; 16 * MAX_SCORE_VECTORS];
        let inv0 = probs(&s0, &mut p0);
        let inv1 = probs(&s1, &mut p1);
        let mut a0 = [_mm512_setzero_ps(); DV];
        let mut a1 = [_mm512_setzero_ps(); DV];
        let vp = rows.add(2 * d + off);
        for j in 0..t {
            let (w0, w1) = (_mm512_set1_ps(p0[j]), _mm512_set1_ps(p1[j]));
            let vj = vp.add(j * row);
            for k in 0..DV {
                let v = _mm512_loadu_ps(vj.add(16 * k));
                a0[k] = _mm512_fmadd_ps(w0, v, a0[k]);
                a1[k] = _mm512_fmadd_ps(w1, v, a1[k]);
            }
        }
        let (o0, o1) = (out.add(i0 * d + off), out.add(i1 * d + off));
        for k in 0..DV {
            _mm512_storeu_ps(o0.add(16 * k), _mm512_mul_ps(a0[k], _mm512_set1_ps(inv0)));
        }
        if i1 != i0 {
            for k in 0..DV {
                _mm512_storeu_ps(o1.add(16 * k), _mm512_mul_ps(a1[k], _mm512_set1_ps(inv1)));
            }
        }
    }
}

/// The same for vector counts without a specialisation.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn attention_any(qkv: &[f32], b: usize, t: usize, d: usize, heads: usize, out: &mut [f32], kt: &mut Vec<f32>) {
    let dh = d / heads;
    let nv = t.div_ceil(16);
    let tp = 16 * nv;
    let scale = 1.0 / (dh as f32).sqrt();
    super::ops::grow(kt, dh * tp);
    let tail: __mmask16 = if t % 16 == 0 { 0xffff } else { ((1u32 << (t % 16)) - 1) as u16 };
    for img in 0..b {
        let rows = &qkv[img * t * 3 * d..(img + 1) * t * 3 * d];
        for h in 0..heads {
            for e in 0..dh {
                let dst = &mut kt[e * tp..(e + 1) * tp];
                for (j, o) in dst.iter_mut().enumerate() {
                    *o = if j < t { rows[j * 3 * d + d + h * dh + e] } else { 0.0 };
                }
            }
            for i in 0..t {
                let qi = &rows[i * 3 * d + h * dh..][..dh];
                let mut sc = [_mm512_setzero_ps(); MAX_SCORE_VECTORS];
                for (e, &q) in qi.iter().enumerate() {
                    let qv = _mm512_set1_ps(q * scale);
                    let kr = kt[e * tp..].as_ptr();
                    for (v, s) in sc.iter_mut().enumerate().take(nv) {
                        *s = _mm512_fmadd_ps(qv, unsafe { _mm512_loadu_ps(kr.add(16 * v)) }, *s);
                    }
                }
                sc[nv - 1] = _mm512_mask_blend_ps(tail, _mm512_set1_ps(f32::NEG_INFINITY), sc[nv - 1]);
                let mut mx = sc[0];
                for s in sc.iter().take(nv).skip(1) {
                    mx = _mm512_max_ps(mx, *s);
                }
                let m = _mm512_set1_ps(_mm512_reduce_max_ps(mx));
                let mut p = [0.0f32; 16 * MAX_SCORE_VECTORS];
                for (v, s) in sc.iter().enumerate().take(nv) {
                    unsafe { _mm512_storeu_ps(p.as_mut_ptr().add(16 * v), _mm512_sub_ps(*s, m)) };
                }
                for x in p[..tp].iter_mut() {
                    *x = math::exp(*x);
                }
                let mut sum = 0.0;
                for x in &p[..t] {
                    sum += x;
                }
                let inv = 1.0 / sum;
                let oi = &mut out[(img * t + i) * d + h * dh..][..dh];
                for (k, o) in oi.chunks_exact_mut(16).enumerate() {
                    let mut acc = _mm512_setzero_ps();
                    for (j, &pj) in p[..t].iter().enumerate() {
                        let vj = unsafe { _mm512_loadu_ps(rows.as_ptr().add(j * 3 * d + 2 * d + h * dh + 16 * k)) };
                        acc = _mm512_fmadd_ps(_mm512_set1_ps(pj), vj, acc);
                    }
                    unsafe { _mm512_storeu_ps(o.as_mut_ptr(), _mm512_mul_ps(acc, _mm512_set1_ps(inv))) };
                }
            }
        }
    }
}

/// [`super::ops::bilinear`] for `c % 16 == 0`.
///
/// # Safety
/// AVX-512F must be available; the shapes as for `ops::bilinear`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
#[allow(clippy::too_many_arguments)]
pub unsafe fn bilinear(x: &[f32], b: usize, h0: usize, w0: usize, c: usize, ty: &[super::ops::Tap], tx: &[super::ops::Tap], y: &mut [f32]) {
    assert!(c % 16 == 0, "bilinear: c is a multiple of 16");
    let (h1, w1) = (ty.len(), tx.len());
    assert!(x.len() >= b * h0 * w0 * c && y.len() >= b * h1 * w1 * c);
    let xp = x.as_ptr();
    let yp = y.as_mut_ptr();
    for img in 0..b {
        for (oy, t) in ty.iter().enumerate() {
            let r0 = unsafe { xp.add((img * h0 + t.i0) * w0 * c) };
            let r1 = unsafe { xp.add((img * h0 + t.i1) * w0 * c) };
            let fy = _mm512_set1_ps(t.f);
            for (ox, u) in tx.iter().enumerate() {
                let dst = unsafe { yp.add(((img * h1 + oy) * w1 + ox) * c) };
                let fx = _mm512_set1_ps(u.f);
                let (o0, o1) = (u.i0 * c, u.i1 * c);
                for ch in (0..c).step_by(16) {
                    // SAFETY: every index is inside the maps (taps are clamped to the source).
                    unsafe {
                        let a0 = _mm512_loadu_ps(r0.add(o0 + ch));
                        let a1 = _mm512_loadu_ps(r0.add(o1 + ch));
                        let b0 = _mm512_loadu_ps(r1.add(o0 + ch));
                        let b1 = _mm512_loadu_ps(r1.add(o1 + ch));
                        let top = _mm512_fmadd_ps(_mm512_sub_ps(a1, a0), fx, a0);
                        let bot = _mm512_fmadd_ps(_mm512_sub_ps(b1, b0), fx, b0);
                        _mm512_storeu_ps(dst.add(ch), _mm512_fmadd_ps(_mm512_sub_ps(bot, top), fy, top));
                    }
                }
            }
        }
    }
}

/// [`super::ops::project_relu`] for `c % 16 == 0`.
///
/// # Safety
/// AVX-512F must be available; `x` holds `y.len()·c` values, `w` `c`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
pub unsafe fn project_relu(x: &[f32], c: usize, w: &[f32], b: f32, y: &mut [f32]) {
    assert!(c % 16 == 0 && x.len() >= y.len() * c && w.len() >= c);
    let nv = c / 16;
    for (o, px) in y.iter_mut().zip(x.chunks_exact(c)) {
        let mut s = _mm512_setzero_ps();
        for v in 0..nv {
            // SAFETY: `16·v + 16 ≤ c` values of the pixel and the weights.
            unsafe { s = _mm512_fmadd_ps(_mm512_loadu_ps(px.as_ptr().add(16 * v)), _mm512_loadu_ps(w.as_ptr().add(16 * v)), s) };
        }
        *o = (_mm512_reduce_add_ps(s) + b).max(0.0);
    }
}

/// [`super::ops::pad_map_bf16`] (with `cp = c`) for `c % 16 == 0`, converting
/// with `vcvtneps2bf16`.
///
/// Invariant: the bits of the portable `pad_map_bf16` (border zeroed by the
/// shared [`super::ops::pad_image`]; `vcvtneps2bf16` rounds to nearest even
/// as `to_bf16_bits_finite` does).
///
/// # Safety
/// AVX-512F and AVX-512 BF16 must be available; the shapes as for `ops::pad_map_bf16`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bf16,avx512bw,avx512vl")]
#[allow(clippy::too_many_arguments)]
pub unsafe fn pad_map_bf16(x: &[f32], b: usize, h: usize, w: usize, c: usize, p: usize, relu: bool, out: &mut [u16]) {
    assert!(c % 16 == 0, "pad_map_bf16: c is a multiple of 16");
    let (hp, wp) = (h + 2 * p, w + 2 * p);
    assert!(x.len() >= b * h * w * c && out.len() >= b * hp * wp * c);
    let zero = _mm512_setzero_ps();
    for img in 0..b {
        // `fill` (`#[inline(always)]`, as `pad_image`) inlines here: it compiles
        // with this function's target features.
        super::ops::pad_image(&mut out[img * hp * wp * c..(img + 1) * hp * wp * c], h, w, c, p, #[inline(always)] |y, dst| {
            let src = &x[(img * h + y) * w * c..(img * h + y + 1) * w * c];
            let dp = dst.as_mut_ptr();
            for k in 0..w * c / 16 {
                // SAFETY: `16·k + 16 ≤ w·c` in the source row and the destination's interior.
                unsafe {
                    let mut v = _mm512_loadu_ps(src.as_ptr().add(16 * k));
                    if relu {
                        v = _mm512_max_ps(v, zero);
                    }
                    let h16: __m256bh = _mm512_cvtneps_pbh(v);
                    _mm256_storeu_si256(dp.add(16 * k).cast(), std::mem::transmute::<__m256bh, __m256i>(h16));
                }
            }
        });
    }
}
