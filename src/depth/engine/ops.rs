//! The engine's non-matrix operations on row-major buffers: LayerNorm,
//! multi-head attention, convolution gathers (im2col), bilinear resizes,
//! the depthwise convolution and channel attention of CDEB.
//!
//! Feature maps are NHWC: `x[((b·H + y)·W + x)·C + c]`. Each function is
//! written once as plain Rust and compiled three times (see [`multiversion`]):
//! portable, and with AVX-512 or AVX2 enabled so the compiler vectorises it.

use super::isa::Isa;
use super::math;

/// The first `n` elements of `v`, growing it (never shrinking: a buffer
/// shared by layers of different sizes is zero-filled only when it grows).
pub(super) fn grow<T: Copy + Default>(v: &mut Vec<T>, n: usize) -> &mut [T] {
    if v.len() < n {
        v.resize(n, T::default());
    }
    &mut v[..n]
}

/// Defines `pub fn name(isa, args…)` running `body` compiled for AVX-512
/// (the AVX-512 families), for AVX2 ([`Isa::Avx2`]) or as portable code.
macro_rules! multiversion {
    ($(#[$m:meta])* pub fn $name:ident($($arg:ident : $ty:ty),* $(,)?) $body:block) => {
        $(#[$m])*
        #[allow(clippy::too_many_arguments)]
        pub fn $name(isa: Isa, $($arg: $ty),*) {
            #[inline(always)]
            #[allow(clippy::too_many_arguments)]
            fn body($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,fma")]
            #[allow(clippy::too_many_arguments)]
            unsafe fn fast($($arg: $ty),*) { body($($arg),*) }
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            #[allow(clippy::too_many_arguments)]
            unsafe fn fast_avx2($($arg: $ty),*) { body($($arg),*) }
            match isa {
                Isa::Portable => body($($arg),*),
                // SAFETY: an AVX2 engine is only built where AVX2 and FMA run.
                #[cfg(target_arch = "x86_64")]
                Isa::Avx2 => unsafe { fast_avx2($($arg),*) },
                // SAFETY: a non-portable engine is only built where AVX-512 runs.
                #[cfg(target_arch = "x86_64")]
                _ => unsafe { fast($($arg),*) },
                #[cfg(not(target_arch = "x86_64"))]
                _ => body($($arg),*),
            }
        }
    };
}
pub(super) use multiversion;

multiversion! {
    /// LayerNorm of `rows` rows of width `d`: `y = (x − μ)/√(σ² + ε)·γ + β`
    /// (biased variance), `x[r·sx..]` → `y[r·sy..]`.
    pub fn layer_norm_auto(x: &[f32], sx: usize, rows: usize, d: usize, gamma: &[f32], beta: &[f32], eps: f32, y: &mut [f32], sy: usize) {
        let inv_d = 1.0 / d as f32;
        for r in 0..rows {
            let xr = &x[r * sx..r * sx + d];
            let mean = xr.iter().sum::<f32>() * inv_d;
            let var = xr.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() * inv_d;
            let inv = 1.0 / (var + eps).sqrt();
            let yr = &mut y[r * sy..r * sy + d];
            for (((o, &v), &g), &b) in yr.iter_mut().zip(xr).zip(gamma).zip(beta) {
                *o = (v - mean) * inv * g + b;
            }
        }
    }
}

/// LayerNorm of `rows` rows of width `d`: `y = (x − μ)/√(σ² + ε)·γ + β`
/// (biased variance), `x[r·sx..]` → `y[r·sy..]`.
#[allow(clippy::too_many_arguments)]
pub fn layer_norm(isa: Isa, x: &[f32], sx: usize, rows: usize, d: usize, gamma: &[f32], beta: &[f32], eps: f32, y: &mut [f32], sy: usize) {
    #[cfg(target_arch = "x86_64")]
    if isa.avx512() && d % 16 == 0 {
        assert!(rows == 0 || (x.len() >= (rows - 1) * sx + d && y.len() >= (rows - 1) * sy + d && gamma.len() >= d && beta.len() >= d));
        // SAFETY: non-portable engines run only where AVX-512 does; shapes checked.
        return unsafe { super::simd::layer_norm(x, sx, rows, d, gamma, beta, eps, y, sy) };
    }
    layer_norm_auto(isa, x, sx, rows, d, gamma, beta, eps, y, sy)
}

/// Multi-head self-attention `O = softmax(Q Kᵀ/√d_h) V` per image and head
/// (see [`attention_auto`]).
pub fn attention(isa: Isa, qkv: &[f32], b: usize, t: usize, d: usize, heads: usize, out: &mut [f32], s: &mut AttentionScratch) {
    #[cfg(target_arch = "x86_64")]
    if isa.avx512() && (d / heads) % 16 == 0 && t <= 16 * super::simd::MAX_SCORE_VECTORS {
        assert!(qkv.len() >= b * t * 3 * d && out.len() >= b * t * d);
        // SAFETY: as above.
        return unsafe { super::simd::attention(qkv, b, t, d, heads, out, &mut s.kt) };
    }
    attention_auto(isa, qkv, b, t, d, heads, out, s)
}

/// Bilinear resize of `x [b, h0, w0, c]` to `y [b, ty.len(), tx.len(), c]`
/// (see [`bilinear_auto`]).
#[allow(clippy::too_many_arguments)]
pub fn bilinear(isa: Isa, x: &[f32], b: usize, h0: usize, w0: usize, c: usize, ty: &[Tap], tx: &[Tap], y: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if isa.avx512() && c % 16 == 0 {
        assert!(ty.iter().all(|t| t.i1 < h0) && tx.iter().all(|t| t.i1 < w0));
        // SAFETY: as above; taps checked against the source size.
        return unsafe { super::simd::bilinear(x, b, h0, w0, c, ty, tx, y) };
    }
    bilinear_auto(isa, x, b, h0, w0, c, ty, tx, y)
}

/// A 1 × 1 convolution to one channel with ReLU (see [`project_relu_auto`]).
pub fn project_relu(isa: Isa, x: &[f32], c: usize, w: &[f32], b: f32, y: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if isa.avx512() && c % 16 == 0 {
        assert!(x.len() >= y.len() * c && w.len() >= c);
        // SAFETY: non-portable engines run only where AVX-512 does; shapes checked.
        return unsafe { super::simd::project_relu(x, c, w, b, y) };
    }
    project_relu_auto(isa, x, c, w, b, y)
}

/// Zero-padding into bf16 with channels padded to `cp` (see [`pad_map_bf16_auto`]).
#[allow(clippy::too_many_arguments)]
pub fn pad_map_bf16(isa: Isa, x: &[f32], b: usize, h: usize, w: usize, c: usize, cp: usize, p: usize, relu: bool, out: &mut [u16]) {
    #[cfg(target_arch = "x86_64")]
    if isa.avx512() && c % 16 == 0 && cp == c && super::isa::avx512_available() {
        // SAFETY: AVX-512 (with BF16) checked; the function checks the lengths.
        return unsafe { super::simd::pad_map_bf16(x, b, h, w, c, p, relu, out) };
    }
    pad_map_bf16_auto(isa, x, b, h, w, c, cp, p, relu, out)
}

/// Buffers [`attention`] reuses.
#[derive(Debug, Default)]
pub struct AttentionScratch {
    /// `Kᵀ` of one head, `[d_h][T]`.
    kt: Vec<f32>,
    /// Scores of one query row, `[T]`.
    scores: Vec<f32>,
}

multiversion! {
    /// Multi-head self-attention `O = softmax(Q Kᵀ/√d_h) V` per image and head.
    /// `qkv [b·t, 3d]` holds `[q | k | v]` per row (heads contiguous inside
    /// each); `out [b·t, d]` gets the heads side by side. Scores are computed
    /// over `t` rounded up to 16 (zero keys) and only the first `t` enter the softmax.
    pub fn attention_auto(qkv: &[f32], b: usize, t: usize, d: usize, heads: usize, out: &mut [f32], s: &mut AttentionScratch) {
        let dh = d / heads;
        let tp = t.next_multiple_of(16);
        let scale = 1.0 / (dh as f32).sqrt();
        s.kt.resize(dh * tp, 0.0);
        s.scores.resize(tp, 0.0);
        for img in 0..b {
            let rows = &qkv[img * t * 3 * d..(img + 1) * t * 3 * d];
            for h in 0..heads {
                for j in 0..t {
                    let kj = &rows[j * 3 * d + d + h * dh..][..dh];
                    for (e, &v) in kj.iter().enumerate() {
                        s.kt[e * tp + j] = v;
                    }
                }
                for e in 0..dh {
                    for v in &mut s.kt[e * tp + t..(e + 1) * tp] {
                        *v = 0.0;
                    }
                }
                for i in 0..t {
                    let qi = &rows[i * 3 * d + h * dh..][..dh];
                    let sc = &mut s.scores[..tp];
                    let q0 = qi[0] * scale;
                    for (o, &k) in sc.iter_mut().zip(&s.kt[..tp]) {
                        *o = q0 * k;
                    }
                    for (e, &q) in qi.iter().enumerate().skip(1) {
                        let q = q * scale;
                        for (o, &k) in sc.iter_mut().zip(&s.kt[e * tp..(e + 1) * tp]) {
                            *o += q * k;
                        }
                    }
                    let max = sc[..t].iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
                    for v in sc.iter_mut() {
                        *v = math::exp(*v - max);
                    }
                    let inv = 1.0 / sc[..t].iter().sum::<f32>();
                    let oi = &mut out[(img * t + i) * d + h * dh..][..dh];
                    let p0 = sc[0] * inv;
                    for (o, &v) in oi.iter_mut().zip(&rows[2 * d + h * dh..][..dh]) {
                        *o = p0 * v;
                    }
                    for (j, &p) in sc[..t].iter().enumerate().skip(1) {
                        let p = p * inv;
                        let vj = &rows[j * 3 * d + 2 * d + h * dh..][..dh];
                        for (o, &v) in oi.iter_mut().zip(vj) {
                            *o += p * v;
                        }
                    }
                }
            }
        }
    }
}

/// Geometry of a 2-D convolution over NHWC maps (square kernel, symmetric padding).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvGeom {
    /// Input height and width.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Input channels.
    pub c: usize,
    /// Kernel side.
    pub k: usize,
    /// Stride.
    pub stride: usize,
    /// Zero padding on each side.
    pub pad: usize,
}

impl ConvGeom {
    /// Output height `⌊(h + 2p − k)/s⌋ + 1`.
    pub fn out_h(&self) -> usize {
        (self.h + 2 * self.pad - self.k) / self.stride + 1
    }

    /// Output width.
    pub fn out_w(&self) -> usize {
        (self.w + 2 * self.pad - self.k) / self.stride + 1
    }

    /// Length `k·k·c` of one gathered row, in `(ky, kx, c)` order.
    pub fn row_len(&self) -> usize {
        self.k * self.k * self.c
    }
}

multiversion! {
    /// im2col: output pixels `first..first + n` (flattened over `[b, out_h, out_w]`)
    /// of a convolution `g` over `x [b, h, w, c]` as rows of `cols` (`[n][k·k·c]`,
    /// `(ky, kx, c)` order, zeros outside the image); `relu` gathers `max(x, 0)`.
    pub fn gather_conv_rows(x: &[f32], g: ConvGeom, first: usize, n: usize, relu: bool, cols: &mut [f32]) {
        let (oh, ow) = (g.out_h(), g.out_w());
        let row = g.row_len();
        for r in 0..n {
            let p = first + r;
            let (img, y, xo) = (p / (oh * ow), (p / ow) % oh, p % ow);
            let dst = &mut cols[r * row..(r + 1) * row];
            for ky in 0..g.k {
                let iy = (y * g.stride + ky) as isize - g.pad as isize;
                for kx in 0..g.k {
                    let ix = (xo * g.stride + kx) as isize - g.pad as isize;
                    let seg = &mut dst[(ky * g.k + kx) * g.c..][..g.c];
                    if iy < 0 || ix < 0 || iy >= g.h as isize || ix >= g.w as isize {
                        seg.fill(0.0);
                    } else {
                        let src = &x[((img * g.h + iy as usize) * g.w + ix as usize) * g.c..][..g.c];
                        if relu {
                            for (o, &v) in seg.iter_mut().zip(src) {
                                *o = v.max(0.0);
                            }
                        } else {
                            seg.copy_from_slice(src);
                        }
                    }
                }
            }
        }
    }
}

/// Zero-pads one NHWC image into `dst [h + 2p, w + 2p, c]`: the `p` rows
/// above and below, then in every row the `p` pixels left and right, are set
/// to `T::default()` (zero for `f32`, `u16`, `i16`), and `fill(y, interior)`
/// converts source row `y` into that row's `w·c` interior values (pixels
/// `p..p + w`), rows in order. The one border-zeroing of the pad maps
/// ([`pad_map`] in f32, [`pad_map_bf16`] and `simd::pad_map_bf16` in bf16,
/// `int16::pad_map` quantized); only their interior conversions differ.
///
/// Invariant: when `fill` writes every value of the slice it is given, every
/// value of `dst` is written exactly once, so the padded map does not depend
/// on what `dst` held (nor on the other images of a batch). `#[inline(always)]`,
/// and callers pass `fill` as an `#[inline(always)]` closure, so both
/// compile inside the (multiversioned) caller with its target features.
///
/// # Panics
/// If `dst` is not `(h + 2p)·(w + 2p)·c` values long.
#[inline(always)]
pub(super) fn pad_image<T: Copy + Default>(dst: &mut [T], h: usize, w: usize, c: usize, p: usize, fill: impl FnMut(usize, &mut [T])) {
    pad_image_with(dst, T::default(), h, w, c, p, fill);
}

/// [`pad_image`] with the border set to `zero` (the integer that stands for
/// 0, e.g. 128 for the offset bytes of `int8::pad_map`); the same invariant.
#[inline(always)]
pub(super) fn pad_image_with<T: Copy>(dst: &mut [T], zero: T, h: usize, w: usize, c: usize, p: usize, mut fill: impl FnMut(usize, &mut [T])) {
    let wp = w + 2 * p;
    assert_eq!(dst.len(), (h + 2 * p) * wp * c, "pad_image: one padded image");
    dst[..p * wp * c].fill(zero);
    dst[(p + h) * wp * c..].fill(zero);
    for y in 0..h {
        let row = &mut dst[(y + p) * wp * c..(y + p + 1) * wp * c];
        row[..p * c].fill(zero);
        row[(p + w) * c..].fill(zero);
        fill(y, &mut row[p * c..(p + w) * c]);
    }
}

multiversion! {
    /// Zero-pads `x [b, h, w, c]` by `p` on every side into `out [b, h+2p, w+2p, c]`
    /// (`max(x, 0)` when `relu`, bf16-rounded when `round`).
    ///
    /// Invariant: every value of `out`'s `b` images is written (border and
    /// interior, [`pad_image`]), each image from its own input alone, and
    /// the interior is `round(relu(x))` value by value, so every build
    /// (portable, AVX2, AVX-512) gives the same bits.
    pub fn pad_map(x: &[f32], b: usize, h: usize, w: usize, c: usize, p: usize, relu: bool, round: bool, out: &mut [f32]) {
        let size = (h + 2 * p) * (w + 2 * p) * c;
        for img in 0..b {
            pad_image(&mut out[img * size..(img + 1) * size], h, w, c, p, #[inline(always)] |y, dst| {
                let src = &x[(img * h + y) * w * c..(img * h + y + 1) * w * c];
                for (o, &v) in dst.iter_mut().zip(src) {
                    let v = if relu { v.max(0.0) } else { v };
                    *o = if round { math::bf16_round(v) } else { v };
                }
            });
        }
    }
}

multiversion! {
    /// [`pad_map`] into bf16 with the channels padded from `c` to `cp` (zeros).
    ///
    /// Invariant: as [`pad_map`] ([`pad_image`] writes every value once), with
    /// each interior value `to_bf16_bits_finite(relu(x))` (round to nearest
    /// even) and channels `c..cp` zero.
    pub fn pad_map_bf16_auto(x: &[f32], b: usize, h: usize, w: usize, c: usize, cp: usize, p: usize, relu: bool, out: &mut [u16]) {
        let size = (h + 2 * p) * (w + 2 * p) * cp;
        for img in 0..b {
            pad_image(&mut out[img * size..(img + 1) * size], h, w, cp, p, #[inline(always)] |y, dst| {
                for xx in 0..w {
                    let src = &x[((img * h + y) * w + xx) * c..][..c];
                    let px = &mut dst[xx * cp..(xx + 1) * cp];
                    for (o, &v) in px[..c].iter_mut().zip(src) {
                        *o = math::to_bf16_bits_finite(if relu { v.max(0.0) } else { v });
                    }
                    for o in &mut px[c..] {
                        *o = 0;
                    }
                }
            });
        }
    }
}

/// Source index pair and weight of one output coordinate of a 1-D bilinear resize.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tap {
    /// Lower source index.
    pub i0: usize,
    /// Upper source index (`min(i0 + 1, n − 1)`).
    pub i1: usize,
    /// Weight of `i1` (`i0` gets `1 − f`).
    pub f: f32,
}

/// Taps of PyTorch's bilinear resize `n_in → n_out`: `align_corners = true`
/// (`s = i·(n_in − 1)/(n_out − 1)`) or half-pixel (`s = max((i + ½)·n_in/n_out − ½, 0)`).
pub fn bilinear_taps(n_in: usize, n_out: usize, align_corners: bool) -> Vec<Tap> {
    (0..n_out)
        .map(|i| {
            let s = if align_corners {
                if n_out > 1 { i as f32 * (n_in - 1) as f32 / (n_out - 1) as f32 } else { 0.0 }
            } else {
                ((i as f32 + 0.5) * n_in as f32 / n_out as f32 - 0.5).max(0.0)
            };
            let i0 = (s.floor() as usize).min(n_in - 1);
            let i1 = (i0 + 1).min(n_in - 1);
            Tap { i0, i1, f: s - i0 as f32 }
        })
        .collect()
}

multiversion! {
    /// Bilinear resize of `x [b, h0, w0, c]` to `y [b, ty.len(), tx.len(), c]` with
    /// the taps of [`bilinear_taps`], separably: each output row blends its two
    /// source rows, `v = r₀ + (r₁ − r₀)·fy` (one contiguous pass), then each
    /// pixel its two columns, `v₀ + (v₁ − v₀)·fx`.
    ///
    /// Eight channels (the DPT head's resize), one (the depth map back to the
    /// frame size) and three (the RGB frame to the input size) get a copy of
    /// the loops with `c` a constant (whole vectors, no per-pixel channel
    /// loop); the same operations.
    pub fn bilinear_auto(x: &[f32], b: usize, h0: usize, w0: usize, c: usize, ty: &[Tap], tx: &[Tap], y: &mut [f32]) {
        match c {
            8 => bilinear_rows(x, b, h0, w0, 8, ty, tx, y),
            1 => bilinear_rows(x, b, h0, w0, 1, ty, tx, y),
            3 => bilinear_rows(x, b, h0, w0, 3, ty, tx, y),
            _ => bilinear_rows(x, b, h0, w0, c, ty, tx, y),
        }
    }
}

/// The loops of [`bilinear_auto`], inlined into each of its copies.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn bilinear_rows(x: &[f32], b: usize, h0: usize, w0: usize, c: usize, ty: &[Tap], tx: &[Tap], y: &mut [f32]) {
    let (h1, w1) = (ty.len(), tx.len());
    let mut rowbuf = vec![0.0f32; w0 * c];
    for img in 0..b {
        let src = &x[img * h0 * w0 * c..(img + 1) * h0 * w0 * c];
        for (oy, t) in ty.iter().enumerate() {
            let r0 = &src[t.i0 * w0 * c..(t.i0 + 1) * w0 * c];
            let r1 = &src[t.i1 * w0 * c..(t.i1 + 1) * w0 * c];
            for ((o, &a), &bb) in rowbuf.iter_mut().zip(r0).zip(r1) {
                *o = a + (bb - a) * t.f;
            }
            let dst = &mut y[(img * h1 + oy) * w1 * c..(img * h1 + oy + 1) * w1 * c];
            for (ox, u) in tx.iter().enumerate() {
                let (v0, v1) = (&rowbuf[u.i0 * c..(u.i0 + 1) * c], &rowbuf[u.i1 * c..(u.i1 + 1) * c]);
                for ((o, &a), &bb) in dst[ox * c..(ox + 1) * c].iter_mut().zip(v0).zip(v1) {
                    *o = a + (bb - a) * u.f;
                }
            }
        }
    }
}

multiversion! {
    /// Depthwise 3 × 3 convolution, padding 1, of `x [b, h, w, c]`:
    /// `y[p, ch] = bias[ch] + Σ_{ky,kx} w[ch·9 + ky·3 + kx]·x[p + (ky−1, kx−1), ch]`.
    pub fn depthwise3x3(x: &[f32], b: usize, h: usize, w: usize, c: usize, wt: &[f32], bias: &[f32], y: &mut [f32], wt_t: &mut Vec<f32>) {
        // Taps transposed to [9][c] so the channel loop is contiguous.
        wt_t.resize(9 * c, 0.0);
        for ch in 0..c {
            for t in 0..9 {
                wt_t[t * c + ch] = wt[ch * 9 + t];
            }
        }
        for img in 0..b {
            for yy in 0..h {
                for xx in 0..w {
                    let dst = &mut y[((img * h + yy) * w + xx) * c..][..c];
                    dst.copy_from_slice(&bias[..c]);
                    for ky in 0..3 {
                        let iy = yy as isize + ky as isize - 1;
                        if iy < 0 || iy >= h as isize {
                            continue;
                        }
                        for kx in 0..3 {
                            let ix = xx as isize + kx as isize - 1;
                            if ix < 0 || ix >= w as isize {
                                continue;
                            }
                            let src = &x[((img * h + iy as usize) * w + ix as usize) * c..][..c];
                            let wk = &wt_t[(ky * 3 + kx) * c..][..c];
                            for ((o, &v), &k) in dst.iter_mut().zip(src).zip(wk) {
                                *o += k * v;
                            }
                        }
                    }
                }
            }
        }
    }
}

multiversion! {
    /// Per-image channel means of `x [b, hw, c]` into `out [b, c]`.
    pub fn channel_mean(x: &[f32], b: usize, hw: usize, c: usize, out: &mut [f32]) {
        let inv = 1.0 / hw as f32;
        for img in 0..b {
            let o = &mut out[img * c..(img + 1) * c];
            o.fill(0.0);
            for p in 0..hw {
                for (s, &v) in o.iter_mut().zip(&x[(img * hw + p) * c..][..c]) {
                    *s += v;
                }
            }
            for s in o.iter_mut() {
                *s *= inv;
            }
        }
    }
}

multiversion! {
    /// CDEB's fusion `x ← x + u ⊙ g` per image: `x, u [b, hw, c]`, gates `g [b, c]`.
    pub fn add_gated(x: &mut [f32], u: &[f32], gate: &[f32], b: usize, hw: usize, c: usize) {
        for img in 0..b {
            let g = &gate[img * c..(img + 1) * c];
            for p in 0..hw {
                let off = (img * hw + p) * c;
                for ((o, &v), &gg) in x[off..off + c].iter_mut().zip(&u[off..off + c]).zip(g) {
                    *o += v * gg;
                }
            }
        }
    }
}

multiversion! {
    /// `x ← σ(x)` elementwise.
    pub fn sigmoid_in_place(x: &mut [f32]) {
        for v in x.iter_mut() {
            *v = math::sigmoid(*v);
        }
    }
}

multiversion! {
    /// A 1 × 1 convolution to one channel with ReLU: `y[p] = max(b + Σ_c w[c]·x[p, c], 0)`
    /// for the pixels `p` of `x [n, c]` (`y` has `n` values).
    pub fn project_relu_auto(x: &[f32], c: usize, w: &[f32], b: f32, y: &mut [f32]) {
        for (o, px) in y.iter_mut().zip(x.chunks_exact(c)) {
            let mut s = 0.0f32;
            for (&v, &k) in px.iter().zip(w) {
                s += v * k;
            }
            *o = (s + b).max(0.0);
        }
    }
}

multiversion! {
    /// `y = a + b` elementwise.
    pub fn add(a: &[f32], b: &[f32], y: &mut [f32]) {
        for ((o, &u), &v) in y.iter_mut().zip(a).zip(b) {
            *o = u + v;
        }
    }
}

multiversion! {
    /// `x += a` elementwise.
    pub fn add_assign(x: &mut [f32], a: &[f32]) {
        for (o, &v) in x.iter_mut().zip(a) {
            *o += v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn taps_match_pytorch_conventions() {
        // align_corners: 3 → 5 samples 0, .5, 1, 1.5, 2.
        let t = bilinear_taps(3, 5, true);
        assert_eq!((t[1].i0, t[1].i1, t[1].f), (0, 1, 0.5));
        assert_eq!((t[4].i0, t[4].i1, t[4].f), (2, 2, 0.0));
        // half-pixel: 2 → 4 samples max(-.25, 0) = 0, .25, .75, 1.25 → clamp.
        let t = bilinear_taps(2, 4, false);
        assert_eq!((t[0].i0, t[0].f), (0, 0.0));
        assert_eq!((t[1].i0, t[1].f), (0, 0.25));
        assert_eq!((t[3].i0, t[3].i1), (1, 1));
    }

    #[test]
    fn gather_pads_with_zeros_and_strides() {
        // 1 image, 3×3, 1 channel, values 1..9; 3×3 kernel, stride 2, pad 1 → 2×2 output.
        let x: Vec<f32> = (1..=9).map(|v| v as f32).collect();
        let g = ConvGeom { h: 3, w: 3, c: 1, k: 3, stride: 2, pad: 1 };
        assert_eq!((g.out_h(), g.out_w()), (2, 2));
        let mut cols = vec![f32::NAN; 4 * 9];
        gather_conv_rows(Isa::Portable, &x, g, 0, 4, false, &mut cols);
        assert_eq!(&cols[..9], &[0., 0., 0., 0., 1., 2., 0., 4., 5.]);
        assert_eq!(&cols[27..], &[5., 6., 0., 8., 9., 0., 0., 0., 0.]);
    }

    #[test]
    fn layer_norm_and_attention_by_hand() {
        let x = [1.0, 2.0, 3.0, 4.0];
        let mut y = [0.0; 4];
        layer_norm(Isa::Portable, &x, 4, 1, 4, &[1.0; 4], &[0.5; 4], 0.0, &mut y, 4);
        let s = 1.25f32.sqrt();
        for (o, v) in y.iter().zip([-1.5, -0.5, 0.5, 1.5]) {
            assert!((o - (v / s + 0.5)).abs() < 1e-6);
        }
        // One head, d = 1, two tokens: q = k = (0, 1), v = (10, 20).
        let qkv = [0.0, 0.0, 10.0, 1.0, 1.0, 20.0];
        let mut out = [0.0; 2];
        attention(Isa::Portable, &qkv, 1, 2, 1, 1, &mut out, &mut AttentionScratch::default());
        assert!((out[0] - 15.0).abs() < 1e-5, "token 0 sees equal scores");
        let p = 1.0 / (1.0 + (-1.0f32).exp());
        assert!((out[1] - (10.0 * (1.0 - p) + 20.0 * p)).abs() < 1e-4);
    }

    /// The eight-channel projection (the fast models' head) gives each
    /// pixel's sum in channel order, bit for bit, at every instruction-set
    /// level. (A 16-pixel-block version of it, the same bits, was slower on
    /// a Zen 5: 2.0–2.1 → 2.9–3.1 % of the fast model's engine samples.)
    #[test]
    fn eight_channel_projection_is_the_per_pixel_sum_bit_for_bit() {
        let v = |n: usize, k: usize| -> Vec<f32> { (0..n).map(|i| ((i * 37 + k * 11) % 101) as f32 / 50.0 - 1.0).collect() };
        let (x, w) = (v(37 * 8, 7), v(8, 8));
        let want: Vec<u32> = x
            .chunks_exact(8)
            .map(|px| {
                let mut s = 0.0f32;
                for (&a, &k) in px.iter().zip(&w) {
                    s += a * k;
                }
                (s + 0.1).max(0.0).to_bits()
            })
            .collect();
        assert!(want.iter().any(|&b| b == 0) && want.iter().any(|&b| b != 0), "both signs before the ReLU");
        for isa in [Isa::Portable, Isa::Avx2, Isa::Avx512].into_iter().filter(|i| i.is_available()) {
            for n in [37, 32, 16, 5] {
                let mut y = vec![f32::NAN; n];
                project_relu(isa, &x, 8, &w, 0.1, &mut y);
                assert_eq!(y.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), want[..n], "{isa:?}, {n} pixels");
            }
        }
    }

    #[test]
    fn hand_vectorised_ops_agree_with_the_portable_ones() {
        if !crate::depth::engine::isa::avx512_available() {
            return;
        }
        let v = |n: usize, k: usize| -> Vec<f32> { (0..n).map(|i| ((i * 37 + k * 11) % 101) as f32 / 50.0 - 1.0).collect() };
        let close = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(u, v)| (u - v).abs() <= 1e-5 * (1.0 + v.abs()));
        let (rows, d) = (7, 48);
        let (x, g, bb) = (v(rows * d, 1), v(d, 2), v(d, 3));
        let (mut a, mut b) = (vec![0.0; rows * d], vec![0.0; rows * d]);
        layer_norm(Isa::Portable, &x, d, rows, d, &g, &bb, 1e-6, &mut a, d);
        layer_norm(Isa::Avx512, &x, d, rows, d, &g, &bb, 1e-6, &mut b, d);
        assert!(close(&b, &a), "layer norm");
        for t in [1, 5, 16, 26, 65] {
            let (bt, dd, heads) = (2, 64, 2);
            let qkv = v(bt * t * 3 * dd, t);
            let (mut a, mut b) = (vec![0.0; bt * t * dd], vec![0.0; bt * t * dd]);
            attention(Isa::Portable, &qkv, bt, t, dd, heads, &mut a, &mut AttentionScratch::default());
            attention(Isa::Avx512, &qkv, bt, t, dd, heads, &mut b, &mut AttentionScratch::default());
            assert!(close(&b, &a), "attention t = {t}");
        }
        let x = v(2 * 5 * 7 * 32, 4);
        let (ty, tx) = (bilinear_taps(5, 11, true), bilinear_taps(7, 3, false));
        let (mut a, mut b) = (vec![0.0; 2 * 11 * 3 * 32], vec![0.0; 2 * 11 * 3 * 32]);
        bilinear(Isa::Portable, &x, 2, 5, 7, 32, &ty, &tx, &mut a);
        bilinear(Isa::Avx512, &x, 2, 5, 7, 32, &ty, &tx, &mut b);
        assert!(close(&b, &a), "bilinear");
        let (x, w) = (v(9 * 32, 5), v(32, 6));
        let (mut a, mut b) = (vec![0.0; 9], vec![0.0; 9]);
        project_relu(Isa::Portable, &x, 32, &w, 0.1, &mut a);
        project_relu(Isa::Avx512, &x, 32, &w, 0.1, &mut b);
        assert!(close(&b, &a), "project_relu");
        let x = v(2 * 3 * 4 * 32, 7);
        let (mut a, mut b) = (vec![7u16; 2 * 5 * 6 * 32], vec![9u16; 2 * 5 * 6 * 32]);
        pad_map_bf16(Isa::Portable, &x, 2, 3, 4, 32, 32, 1, true, &mut a);
        pad_map_bf16(Isa::Avx512, &x, 2, 3, 4, 32, 32, 1, true, &mut b);
        assert_eq!(a, b, "pad_map_bf16 (round to nearest even both ways)");
    }

    #[test]
    fn simd_and_portable_agree() {
        if !crate::depth::engine::isa::avx512_available() {
            return;
        }
        let x: Vec<f32> = (0..2 * 5 * 7 * 19).map(|i| ((i * 37) % 101) as f32 / 50.0 - 1.0).collect();
        let (ty, tx) = (bilinear_taps(5, 11, true), bilinear_taps(7, 3, false));
        let mut a = vec![0.0; 2 * 11 * 3 * 19];
        let mut b = a.clone();
        bilinear(Isa::Portable, &x, 2, 5, 7, 19, &ty, &tx, &mut a);
        bilinear(Isa::Avx512, &x, 2, 5, 7, 19, &ty, &tx, &mut b);
        for (u, v) in a.iter().zip(&b) {
            assert!((u - v).abs() < 1e-6);
        }
    }

    /// The AVX2 build of the ops is the portable code compiled for AVX2 +
    /// FMA: LLVM neither contracts `a·b + c` into an FMA nor reorders float
    /// sums without being asked, so it computes the portable results bit
    /// for bit (the claim of `isa::Isa::Avx2`).
    #[test]
    fn the_avx2_ops_equal_the_portable_ones_bitwise() {
        if !crate::depth::engine::isa::avx2_available() {
            return;
        }
        let v = |n: usize, k: usize| -> Vec<f32> { (0..n).map(|i| ((i * 37 + k * 11) % 101) as f32 / 50.0 - 1.0).collect() };
        let bits = |a: &[f32]| a.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let (rows, d) = (7, 48);
        let (x, g, bb) = (v(rows * d, 1), v(d, 2), v(d, 3));
        let (mut a, mut b) = (vec![0.0; rows * d], vec![0.0; rows * d]);
        layer_norm(Isa::Portable, &x, d, rows, d, &g, &bb, 1e-6, &mut a, d);
        layer_norm(Isa::Avx2, &x, d, rows, d, &g, &bb, 1e-6, &mut b, d);
        assert_eq!(bits(&a), bits(&b), "layer norm");
        for t in [1, 5, 16, 26, 65] {
            let (bt, dd, heads) = (2, 64, 2);
            let qkv = v(bt * t * 3 * dd, t);
            let (mut a, mut b) = (vec![0.0; bt * t * dd], vec![0.0; bt * t * dd]);
            attention(Isa::Portable, &qkv, bt, t, dd, heads, &mut a, &mut AttentionScratch::default());
            attention(Isa::Avx2, &qkv, bt, t, dd, heads, &mut b, &mut AttentionScratch::default());
            assert_eq!(bits(&a), bits(&b), "attention t = {t}");
        }
        let x = v(2 * 5 * 7 * 32, 4);
        let (ty, tx) = (bilinear_taps(5, 11, true), bilinear_taps(7, 3, false));
        let (mut a, mut b) = (vec![0.0; 2 * 11 * 3 * 32], vec![0.0; 2 * 11 * 3 * 32]);
        bilinear(Isa::Portable, &x, 2, 5, 7, 32, &ty, &tx, &mut a);
        bilinear(Isa::Avx2, &x, 2, 5, 7, 32, &ty, &tx, &mut b);
        assert_eq!(bits(&a), bits(&b), "bilinear");
        let (x, w) = (v(9 * 32, 5), v(32, 6));
        let (mut a, mut b) = (vec![0.0; 9], vec![0.0; 9]);
        project_relu(Isa::Portable, &x, 32, &w, 0.1, &mut a);
        project_relu(Isa::Avx2, &x, 32, &w, 0.1, &mut b);
        assert_eq!(bits(&a), bits(&b), "project_relu");
    }
}
