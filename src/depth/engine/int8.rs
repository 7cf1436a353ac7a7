//! [`Precision::Int8`](super::Precision::Int8): the engine's matrix
//! products `C = ε(A·W)` on 8-bit integers with exact 32-bit sums — the
//! quantization of [`super::int16`] with `Q_A = Q_W = 127`, on AVX-512 VNNI's
//! `vpdpbusd` (64 multiply-adds per instruction, twice `vpdpwssd`'s).
//!
//! # Quantization
//!
//! As [`super::int16`]'s, with 8-bit integers: weights symmetric per output
//! column (`q_w ∈ [−127, 127]`, [`QWeights8::pack`], once), activations
//! symmetric per row for dense layers and im2col rows ([`quantize_rows`]) and
//! per image for the implicit-GEMM convolutions ([`pad_map`]), the same
//! `scale_of` and round-half-to-even `quantize`. A frame's result does not
//! depend on the other frames of its batch (see [`super::gemm`]).
//!
//! # Offset activations
//!
//! `vpdpbusd` multiplies *unsigned* bytes by signed ones. An activation is
//! stored as the byte `u = q_a + 128 ∈ [1, 255]` (a zero — padding included —
//! is [`ZERO`] = 128), and the product takes the offset back out with the
//! weights' column sums, in i32:
//! `Σ_k q_a·q_w = Σ_k u·q_w − 128·Σ_k q_w[k, j]` ([`QWeights8`] keeps
//! `128·Σ_k q_w` per column). Exact: `|Σ_k u·q_w| ≤ k·255·127`, so every
//! `k ≤` [`K_MAX`] fits (longer reductions are refused when packing), and the
//! AVX-512 kernel ([`super::avx512_int8`]) and the portable one here give the
//! same bits — those of the int16 code run with 8-bit constants.
//!
//! # Product and epilogue
//!
//! `s = ((Σ u·q_w − 128·Σ q_w) as f32)·s_a[i]·s_w[j]` (two f32 products, in
//! that order), then the unchanged f32 epilogue
//! ([`super::gemm::store_rows`]).
//!
//! # Layouts
//!
//! - Weights: per segment (tap) of `seg_len` rows, `⌈seg_len/4⌉` *quads* of
//!   rows; panels of 32 (or 16) columns as `[quads][width][4]` i8, a
//!   segment's last quad and the columns past `n` zero.
//! - `A` ([`QRows`] of u8): quad `p` of segment `t` of row `i` is the four
//!   bytes at `i·lda + taps[t] + 4p`. A segment's last quad reads up to three
//!   values past the segment, which meet zero weights, so the buffer must
//!   hold them.

use super::gemm::{Epilogue, MR, NR, Out, Rows, for_each_block, panels};
use super::int16::{QRows, narrow_copy, pad_map_with, quantize, quantize_rows_with, scale_of};
use super::isa::Isa;
use super::ops::{grow, multiversion};

/// Largest integer of either operand: `Q_A = Q_W = 2⁷ − 1`.
pub const QMAX: i32 = 127;
/// The byte an activation of 0 is stored as (`u = q_a + 128`).
pub const ZERO: u8 = 128;
/// Longest reduction whose i32 sum of offset products cannot overflow:
/// `k·255·127 ≤ 2³¹ − 1` (66,311).
pub const K_MAX: usize = (i32::MAX as i64 / (255 * QMAX as i64)) as usize;

/// `Ok` when a reduction of length `k` fits the i32 accumulators
/// (`k ≤` [`K_MAX`]); else the message a user sees.
pub fn check_k(k: usize) -> Result<(), String> {
    if k <= K_MAX {
        Ok(())
    } else {
        Err(format!("precision = \"int8\" sums at most {K_MAX} products exactly (offset 8-bit activations × 8-bit weights in i32); this model has a layer with k = {k} (use \"int16\", \"f32\" or \"bf16\")"))
    }
}

/// The stored byte of `v` at inverse scale `inv`: `quantize(v) + 128`.
#[inline(always)]
fn offset_byte(v: f32, inv: f32) -> u8 {
    (quantize(v, inv, QMAX) as i32 + ZERO as i32) as u8
}

/// Column-quantized 8-bit weights (see the module docs).
#[derive(Debug, Clone)]
pub struct QWeights8 {
    /// Columns `n`.
    pub n: usize,
    /// Quads per segment, `⌈seg_len/4⌉`.
    pub seg_quads: usize,
    /// Quads of the whole reduction, `segments·seg_quads`.
    pub quads: usize,
    /// Panels `[quads][width][4]`, width 32 or (last ≤ 16 columns) 16.
    panels: Vec<i8>,
    /// `s_w[j]` for every panel column (0 past `n`).
    scale: Vec<f32>,
    /// `128·Σ_k q_w[k, j]` for every panel column (0 past `n`).
    offset: Vec<i32>,
    /// The last panel again, as pairs of quads, when it has at most
    /// [`NARROW`](super::int16::NARROW) columns and the segments an even number of quads (else
    /// empty): `[quads/2][8][2][4]`, as [`super::int16::QWeights`]'s narrow
    /// copy with quads for pairs ([`Self::narrow`]).
    narrow: Vec<i8>,
}

impl QWeights8 {
    /// Packs row-major `w [segments·seg_len, n]`.
    ///
    /// Invariant: panel `p` of [`super::gemm::panels`]`(n, 4·quads)` lies at
    /// its `off`, the offset the kernels' [`super::gemm::for_each_block!`]
    /// reads it from; columns past `n` and a segment's last quad past
    /// `seg_len` are zero; `offset[j] = 128·Σ_k q_w[k, j]` over the packed integers.
    ///
    /// # Panics
    /// If `w.len() ≠ segments·seg_len·n` or the reduction is longer than
    /// [`K_MAX`] (callers check with [`check_k`] first).
    pub fn pack(w: &[f32], segments: usize, seg_len: usize, n: usize) -> Self {
        let k = segments * seg_len;
        assert_eq!(w.len(), k * n, "weights: expected {k}×{n} values");
        if let Err(m) = check_k(k) {
            panic!("{m}");
        }
        let seg_quads = seg_len.div_ceil(4);
        let quads = segments * seg_quads;
        let total: usize = panels(n, 1).map(|p| p.width).sum();
        let (mut scale, mut inv) = (vec![0.0f32; total], vec![0.0f32; total]);
        for j in 0..n {
            let max = (0..k).fold(0.0f32, |m, kk| m.max(w[kk * n + j].abs()));
            (scale[j], inv[j]) = scale_of(max, QMAX);
        }
        let mut offset = vec![0i32; total];
        let mut packed = vec![0i8; quads * 4 * total];
        for pn in panels(n, 4 * quads) {
            let (j0, width) = (pn.j0, pn.width);
            let panel = &mut packed[pn.off..pn.off + quads * 4 * width];
            for t in 0..segments {
                for e in 0..seg_len {
                    let p = t * seg_quads + e / 4;
                    let row = &w[(t * seg_len + e) * n..][..n];
                    for j in 0..pn.cols {
                        let q = quantize(row[j0 + j], inv[j0 + j], QMAX);
                        panel[(p * width + j) * 4 + e % 4] = q as i8;
                        offset[j0 + j] += ZERO as i32 * q as i32;
                    }
                }
            }
        }
        // The narrow copy of a last panel of ≤ 8 columns (see `int16`).
        let narrow = narrow_copy(&packed, n, quads, seg_quads, 4);
        Self { n, seg_quads, quads, panels: packed, scale, offset, narrow }
    }

    /// The last panel as pairs of quads, or `None`: when `Some`, pair `P`
    /// (quads `2P`, `2P + 1`, never split by a segment) is the 64 bytes at
    /// `64·P`, i32 lane `2j + e` holding quad `2P + e` of column `j < 8` and
    /// the lanes past the last column zero.
    ///
    /// Invariant: the same integers as the last panel, rearranged (so lanes
    /// `2j` and `2j + 1` summed are column `j`'s exact sum).
    pub(super) fn narrow(&self) -> Option<&[i8]> {
        (!self.narrow.is_empty()).then_some(&self.narrow[..])
    }

    /// The same panels without the narrow copy: the A/B of `int8_kernel_timing`.
    #[cfg(test)]
    pub(super) fn without_narrow(&self) -> Self {
        Self { narrow: Vec::new(), ..self.clone() }
    }

    /// The panel of `width` columns starting at offset `off`.
    pub(super) fn panel(&self, off: usize, width: usize) -> &[i8] {
        &self.panels[off..off + self.quads * 4 * width]
    }

    /// `s_w[j0..j0 + width]`.
    pub(super) fn scales(&self, j0: usize, width: usize) -> &[f32] {
        &self.scale[j0..j0 + width]
    }

    /// `128·Σ_k q_w[k, j]` for `j0..j0 + width`.
    pub(super) fn offsets(&self, j0: usize, width: usize) -> &[i32] {
        &self.offset[j0..j0 + width]
    }

    /// The integer weight `q_w[kk, j]` of reduction row `kk` (segment-major, as packed).
    ///
    /// # Panics
    /// If `j` lies past the last panel.
    pub fn q(&self, seg_len: usize, kk: usize, j: usize) -> i8 {
        let (t, e) = (kk / seg_len, kk % seg_len);
        let p = t * self.seg_quads + e / 4;
        let pn = panels(self.n, 4 * self.quads).find(|pn| j < pn.j0 + pn.width).expect("int8 weights: column past the panels");
        self.panels[pn.off + (p * pn.width + j - pn.j0) * 4 + e % 4]
    }

    /// The column scale `s_w[j]`.
    pub fn scale(&self, j: usize) -> f32 {
        self.scale[j]
    }
}

multiversion! {
    /// Dense rows `a[i·lda..i·lda + k]` → offset bytes `out [m][kp]` (`kp = k`
    /// rounded up to a multiple of 4, the pad [`ZERO`]) with one scale per
    /// row into `scale [m]` (`max|a|` of the row over 127;
    /// `int16::quantize_rows_with`).
    pub fn quantize_rows_into(a: &[f32], lda: usize, m: usize, k: usize, out: &mut [u8], scale: &mut [f32]) {
        quantize_rows_with(a, lda, m, k, k.next_multiple_of(4), QMAX, ZERO, #[inline(always)] |v, inv| offset_byte(v, inv), out, scale);
    }
}

/// [`quantize_rows_into`] into growing buffers; returns the rows (`lda = kp`, one scale per row).
///
/// # Panics
/// If `a` is not dense (`taps ≠ [0]`) or shorter than its rows.
pub fn quantize_rows<'a>(isa: Isa, a: &Rows<f32>, k: usize, out: &'a mut Vec<u8>, scale: &'a mut Vec<f32>) -> QRows<'a, u8> {
    assert_eq!(a.taps, [0], "int8: segmented rows are quantized per image (pad_map)");
    assert!(a.m == 0 || a.data.len() >= (a.m - 1) * a.lda + k, "int8: A is shorter than {} rows of {k}", a.m);
    let kp = k.next_multiple_of(4);
    grow(out, a.m * kp);
    grow(scale, a.m);
    quantize_rows_into(isa, a.data, a.lda, a.m, k, &mut out[..a.m * kp], &mut scale[..a.m]);
    QRows { data: &out[..a.m * kp], lda: kp, m: a.m, taps: &[0], scale: &scale[..a.m], rows_per_scale: 1 }
}

multiversion! {
    /// Pads `x [b, h, w, c]` by `p` on every side into the offset bytes
    /// `out [b, h+2p, w+2p, c]` (border [`ZERO`]; `max(x, 0)` first when
    /// `relu`), one scale per image into `scale [b]`
    /// (`int16::pad_map_with`: an image's bytes depend on that image alone).
    pub fn pad_map(x: &[f32], b: usize, h: usize, w: usize, c: usize, p: usize, relu: bool, out: &mut [u8], scale: &mut [f32]) {
        pad_map_with(x, b, h, w, c, p, relu, QMAX, ZERO, #[inline(always)] |v, inv| offset_byte(v, inv), out, scale);
    }
}

/// `C = ε(A·W)` on the integers (see the module docs): the AVX-512 VNNI
/// kernel where it runs and `isa` is [`Isa::Avx512`] or [`Isa::Amx`], else
/// the portable one (the same bits).
///
/// # Panics
/// If `A` is too short for its rows (each segment read as `4·seg_quads`
/// values), the taps do not match the weights' segments, or `C` is too short.
pub fn gemm(isa: Isa, a: QRows<u8>, w: &QWeights8, segments: usize, mut out: Out, ep: &Epilogue, acc: &mut Vec<f32>) {
    assert_eq!(a.taps.len(), segments, "int8 gemm: {} taps for {segments} weight segments", a.taps.len());
    if a.m == 0 {
        return;
    }
    let last = a.taps.iter().max().copied().unwrap_or(0) + 4 * w.seg_quads;
    assert!(a.data.len() >= (a.m - 1) * a.lda + last, "int8 gemm: A is shorter than {} rows at stride {}", a.m, a.lda);
    assert!(a.rows_per_scale > 0 && a.scale.len() > (a.m - 1) / a.rows_per_scale, "int8 gemm: a scale per group of {} rows", a.rows_per_scale);
    super::gemm::check_out(a.m, w.n, &mut out, ep);
    grow(acc, MR * NR);
    if matches!(isa, Isa::Avx512 | Isa::Amx) && super::avx512_int8::available() {
        // SAFETY: AVX-512 VNNI runs here (checked); the buffers were checked above.
        unsafe { super::avx512_int8::blocked(a, w, out, ep, &mut acc[..MR * NR]) };
    } else {
        blocked_portable(a, w, out, ep, &mut acc[..MR * NR]);
    }
}

/// The portable product ([`super::gemm::for_each_block!`]): `12 × 32`
/// blocks of i32 sums of offset bytes times weights, quad by quad in the
/// order of the taps, the offset taken out and dequantized as the AVX-512
/// kernel does, `((acc − 128·Σq_w) as f32)·s_a·s_w`.
fn blocked_portable(a: QRows<u8>, w: &QWeights8, mut out: Out, ep: &Epilogue, acc: &mut [f32]) {
    for_each_block!(a.m, w.n, 4 * w.quads, acc, &mut out, ep, |blk| {
        let (i0, rows, width) = (blk.i0, blk.rows, blk.panel.width);
        let panel = w.panel(blk.panel.off, width);
        let mut block = [[0i32; NR]; MR];
        let mut p = 0;
        for &tap in a.taps {
            for e in 0..w.seg_quads {
                let brow = &panel[p * 4 * width..(p + 1) * 4 * width];
                for (r, row) in block.iter_mut().enumerate().take(rows) {
                    let at = (i0 + r) * a.lda + tap + 4 * e;
                    let u = &a.data[at..at + 4];
                    for (x, b) in row[..width].iter_mut().zip(brow.chunks_exact(4)) {
                        *x += u[0] as i32 * b[0] as i32 + u[1] as i32 * b[1] as i32 + u[2] as i32 * b[2] as i32 + u[3] as i32 * b[3] as i32;
                    }
                }
                p += 1;
            }
        }
        let (sw, zo) = (w.scales(blk.panel.j0, width), w.offsets(blk.panel.j0, width));
        let mut sa = [0.0f32; MR];
        a.row_scales(i0, &mut sa[..rows]);
        for ((r, row), &sa) in block.iter().enumerate().take(rows).zip(&sa) {
            for (((o, &x), &s), &z) in acc[r * NR..r * NR + width].iter_mut().zip(&row[..width]).zip(sw).zip(zo) {
                *o = (x - z) as f32 * sa * s;
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::super::Precision;
    use super::super::gemm::{Act, GemmScratch, PackedWeights, gemm};
    use super::super::int16::{NARROW, max_abs};
    use super::*;

    fn values(n: usize, seed: u32) -> Vec<f32> {
        (0..n).map(|i| (((i as u32).wrapping_mul(2654435761).wrapping_add(seed.wrapping_mul(40503)) >> 8) % 2001) as f32 / 1000.0 - 1.0).collect()
    }

    /// The kernels to compare: portable and AVX-512 (VNNI where it runs).
    fn isas() -> Vec<Isa> {
        [Isa::Portable, Isa::Avx512].into_iter().filter(|i| i.is_available()).collect()
    }

    /// The product as the module docs define it, from the quantized integers
    /// in i64: `(Σ q_a·q_w) as f32 · s_a · s_w`, then the epilogue — what
    /// every kernel must give bit for bit.
    fn exact(a: &[f32], m: usize, k: usize, w: &[f32], n: usize, ep: &Epilogue, c0: &[f32]) -> Vec<f32> {
        let qw = QWeights8::pack(w, 1, k, n);
        let mut c = c0.to_vec();
        for i in 0..m {
            let row = &a[i * k..(i + 1) * k];
            let (sa, inv) = scale_of(max_abs(row), QMAX);
            for j in 0..n {
                let s: i64 = (0..k).map(|kk| quantize(row[kk], inv, QMAX) as i64 * qw.q(k, kk, j) as i64).sum();
                let mut v = s as i32 as f32 * sa * qw.scale(j);
                if let Some(b) = ep.bias {
                    v += b[j];
                }
                v = match ep.act {
                    Act::Identity => v,
                    Act::Relu => v.max(0.0),
                    Act::Gelu => super::super::math::gelu(v),
                };
                if let Some(s) = ep.scale {
                    v *= s[j];
                }
                if ep.accumulate {
                    c[i * n + j] += v;
                } else {
                    c[i * n + j] = v;
                }
            }
        }
        c
    }

    #[test]
    fn the_int8_product_is_the_exact_product_of_the_quantized_integers_on_every_kernel() {
        for isa in isas() {
            for &(m, k, n) in &[(1, 1, 1), (5, 3, 17), (13, 41, 33), (26, 128, 96), (37, 70, 16), (64, 33, 65), (7, 588, 64), (12, 72, 8), (9, 16, 3), (10, 24, 40), (3, 12, 8)] {
                let mut a = values(m * k, 1);
                // Rows of very different magnitudes (each has its own scale), one all zero.
                for (i, v) in a.iter_mut().enumerate() {
                    *v *= [1.0, 30.0, 0.01, 0.0][(i / k) % 4];
                }
                let w = values(k * n, 2);
                let (bias, scale, c0) = (values(n, 3), values(n, 4), values(m * n, 5));
                let packed = PackedWeights::new(&w, k, n, isa, Precision::Int8);
                // The AVX-512 kernel's narrow path serves a last panel of ≤ 8
                // columns when the quads come in whole pairs per segment.
                let narrow = packed.int8().expect("int8 panels").narrow().is_some();
                assert_eq!(narrow, n % 32 <= NARROW && n % 32 > 0 && k.div_ceil(4) % 2 == 0, "{m}x{k}x{n}: narrow panel");
                for ep in [
                    Epilogue::default(),
                    Epilogue::bias_act(&bias, Act::Relu),
                    Epilogue { bias: Some(&bias), act: Act::Gelu, scale: Some(&scale), accumulate: true },
                ] {
                    let mut c = c0.clone();
                    gemm(isa, Rows { data: &a, lda: k, m, taps: &[0] }, &packed, Out::Dense { c: &mut c, ldc: n }, &ep, &mut GemmScratch::default());
                    let want = exact(&a, m, k, &w, n, &ep, &c0);
                    assert_eq!(c, want, "{isa:?} {m}x{k}x{n} {ep:?}");
                }
            }
        }
    }

    #[test]
    fn the_int8_product_is_within_a_few_quantization_steps_of_the_float_product() {
        // 8-bit steps: |C − A·W| ≤ Σ_k (|a|·Δw + |w|·Δa)/2 + k·Δa·Δw/4 (1 % slack).
        let (m, k, n) = (9, 96, 40);
        let a = values(m * k, 7);
        let w = values(k * n, 8);
        for isa in isas() {
            let packed = PackedWeights::new(&w, k, n, isa, Precision::Int8);
            let mut c = vec![0.0; m * n];
            gemm(isa, Rows { data: &a, lda: k, m, taps: &[0] }, &packed, Out::Dense { c: &mut c, ldc: n }, &Epilogue::default(), &mut GemmScratch::default());
            for i in 0..m {
                let row = &a[i * k..(i + 1) * k];
                let da = row.iter().fold(0.0f64, |x, v| x.max(v.abs() as f64)) / QMAX as f64;
                for j in 0..n {
                    let dw = (0..k).fold(0.0f64, |x, kk| x.max(w[kk * n + j].abs() as f64)) / QMAX as f64;
                    let (mut s, mut bound) = (0.0f64, 0.0f64);
                    for kk in 0..k {
                        let (av, wv) = (row[kk] as f64, w[kk * n + j] as f64);
                        s += av * wv;
                        bound += av.abs() * dw / 2.0 + wv.abs() * da / 2.0 + da * dw / 4.0;
                    }
                    let got = c[i * n + j] as f64;
                    assert!((got - s).abs() <= 1.01 * bound + 1e-5, "{isa:?} [{i},{j}]: {got} vs {s} (bound {bound})");
                }
            }
        }
    }

    #[test]
    fn the_largest_offset_sums_do_not_overflow() {
        // Every activation at −127 (byte 1) or +127 (byte 255), weights at ±127.
        let (m, k, n) = (3, 4096, 16);
        let a: Vec<f32> = (0..m * k).map(|i| if i / k == 1 { -1.0 } else { 1.0 }).collect();
        let w = vec![1.0f32; k * n];
        for isa in isas() {
            let packed = PackedWeights::new(&w, k, n, isa, Precision::Int8);
            let mut c = vec![0.0; m * n];
            gemm(isa, Rows { data: &a, lda: k, m, taps: &[0] }, &packed, Out::Dense { c: &mut c, ldc: n }, &Epilogue::default(), &mut GemmScratch::default());
            for (i, row) in c.chunks(n).enumerate() {
                let want = if i == 1 { -(k as f32) } else { k as f32 };
                assert!(row.iter().all(|&v| (v - want).abs() <= 1e-5 * k as f32), "{isa:?} row {i}: {row:?} vs {want}");
            }
        }
        assert!(K_MAX as i64 * 255 * QMAX as i64 <= i32::MAX as i64);
        assert!((K_MAX as i64 + 1) * 255 * QMAX as i64 > i32::MAX as i64);
        let err = PackedWeights::from_out_in(&vec![0.5; 2 * (K_MAX + 1)], 2, 1, K_MAX + 1, Isa::Portable, Precision::Int8).unwrap_err().to_string();
        assert!(err.contains("int8") && err.contains(&format!("k = {}", K_MAX + 1)), "{err}");
    }

    #[test]
    fn a_convolution_over_the_padded_bytes_is_exact_per_image_and_independent_of_the_batch() {
        // Three 5 × 6 images of 9 channels (magnitudes ×1, ×40, ×0.02) as a 3 × 3
        // same-size conv: a segment is 27 values, so its last quad reads one past it.
        let (b, h, w, c, n) = (3usize, 5usize, 6usize, 9usize, 20usize);
        let (hp, wp) = (h + 2, w + 2);
        let mut x = values(b * h * w * c, 21);
        for (i, v) in x.iter_mut().enumerate() {
            *v *= [1.0, 40.0, 0.02][i / (h * w * c)];
        }
        let mut q = vec![ZERO; b * hp * wp * c + 3 * wp * c + 4];
        let mut s = vec![0.0; b];
        pad_map(Isa::Portable, &x, b, h, w, c, 1, true, &mut q[..b * hp * wp * c], &mut s);
        let taps: Vec<usize> = (0..3).map(|ky| ky * wp * c).collect();
        let wt = values(9 * c * n, 22);
        let bias = values(n, 23);
        let ep = Epilogue::bias_act(&bias, Act::Relu);
        for isa in isas() {
            let packed = PackedWeights::segmented(&wt, 3, 3 * c, n, isa, Precision::Int8);
            let qw = packed.int8().unwrap();
            let mut stacked = vec![f32::NAN; b * h * w * n];
            let rows = QRows { data: &q, lda: c, m: b * hp * wp, taps: &taps, scale: &s, rows_per_scale: hp * wp };
            super::gemm(isa, rows, qw, 3, Out::Padded { c: &mut stacked, ldc: n, wp, w, hp, h }, &ep, &mut Vec::new());
            for img in 0..b {
                let mut alone = vec![f32::NAN; h * w * n];
                let rows = QRows { data: &q[img * hp * wp * c..], lda: c, m: h * wp, taps: &taps, scale: &s[img..], rows_per_scale: hp * wp };
                super::gemm(isa, rows, qw, 3, Out::Padded { c: &mut alone, ldc: n, wp, w, hp: h, h }, &ep, &mut Vec::new());
                assert_eq!(alone, stacked[img * h * w * n..(img + 1) * h * w * n], "{isa:?}: image {img} alone differs from the stack");
                // Exactly the integers' product: Σ (u − 128)·q_w over the 3 × 3 window.
                for y in 0..h {
                    for xx in 0..w {
                        for j in 0..n {
                            let mut sum = 0i64;
                            for ky in 0..3 {
                                for e in 0..3 * c {
                                    let u = q[img * hp * wp * c + ((y + ky) * wp + xx) * c + e] as i64;
                                    sum += (u - ZERO as i64) * qw.q(3 * c, ky * 3 * c + e, j) as i64;
                                }
                            }
                            let want = (sum as i32 as f32 * s[img] * qw.scale(j) + bias[j]).max(0.0);
                            assert_eq!(alone[(y * w + xx) * n + j], want, "{isa:?} image {img} ({y},{xx},{j})");
                        }
                    }
                }
            }
        }
    }

    /// Not a test: single-thread GMAC/s of the AVX-512 VNNI int16 and int8
    /// products on the decoder's 3 × 3 convolution shapes and two dense
    /// encoder shapes (ReLU epilogue; int8 with and without the narrow panel
    /// where it has one), alternated five times, fastest kept:
    /// `cargo test --profile bench -p colonav --lib int8_kernel_timing -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn int8_kernel_timing() {
        use super::super::int16;
        use std::time::Instant;
        if !super::super::avx512_int8::available() {
            return;
        }
        for &(h, w, c, n) in &[(56usize, 56usize, 16usize, 16usize), (32, 32, 16, 16), (16, 16, 32, 32), (56, 56, 8, 8), (32, 32, 16, 8), (1, 272, 64, 192), (1, 272, 256, 64)] {
            let dense = h == 1;
            let (hp, wp) = if dense { (1, w) } else { (h + 2, w + 2) };
            let x: Vec<f32> = (0..h * w * c).map(|i| ((i * 7919) % 2001) as f32 / 1000.0 - 1.0).collect();
            let (segments, seg_len) = if dense { (1, c) } else { (3, 3 * c) };
            let taps: Vec<usize> = if dense { vec![0] } else { (0..3).map(|ky| ky * wp * c).collect() };
            let wt: Vec<f32> = (0..segments * seg_len * n).map(|i| ((i * 104729) % 2001) as f32 / 1000.0 - 1.0).collect();
            let bias = vec![0.1f32; n];
            let ep = Epilogue::bias_act(&bias, Act::Relu);
            let mut y = vec![0.0f32; h * w * n];
            let reps = 200;
            let rows_n = if dense { w } else { h * wp };
            let macs = (rows_n * segments * seg_len * n * reps) as f64;
            let p16 = PackedWeights::segmented(&wt, segments, seg_len, n, Isa::Avx512, Precision::Int16);
            let p8 = PackedWeights::segmented(&wt, segments, seg_len, n, Isa::Avx512, Precision::Int8);
            let len = hp * wp * c + 4 * wp * c + 64;
            let (mut q16, mut q8) = (vec![0i16; len], vec![ZERO; len]);
            let (mut s16, mut s8) = (vec![0.0f32; rows_n], vec![0.0f32; rows_n]);
            if dense {
                int16::quantize_rows_into(Isa::Avx512, &x, c, w, c, &mut q16[..w * c], &mut s16[..w]);
                quantize_rows_into(Isa::Avx512, &x, c, w, c, &mut q8[..w * c], &mut s8[..w]);
            } else {
                int16::pad_map(Isa::Avx512, &x, 1, h, w, c, 1, false, &mut q16[..hp * wp * c], &mut s16[..1]);
                pad_map(Isa::Avx512, &x, 1, h, w, c, 1, false, &mut q8[..hp * wp * c], &mut s8[..1]);
            }
            let rps = if dense { 1 } else { hp * wp };
            let mut acc = Vec::new();
            let (mut t16, mut t8, mut t8w) = (f64::MAX, f64::MAX, f64::MAX);
            let wide = p8.int8().unwrap().without_narrow();
            let narrow = p8.int8().unwrap().narrow().is_some();
            for _ in 0..5 {
                if narrow {
                    let t = Instant::now();
                    for _ in 0..reps {
                        let rows = QRows { data: &q8, lda: c, m: rows_n, taps: &taps, scale: &s8, rows_per_scale: rps };
                        let o = if dense { Out::Dense { c: &mut y, ldc: n } } else { Out::Padded { c: &mut y, ldc: n, wp, w, hp: h, h } };
                        super::gemm(Isa::Avx512, rows, &wide, segments, o, &ep, &mut acc);
                    }
                    t8w = t8w.min(t.elapsed().as_secs_f64());
                }
                let t = Instant::now();
                for _ in 0..reps {
                    let rows = QRows { data: &q16, lda: c, m: rows_n, taps: &taps, scale: &s16, rows_per_scale: rps };
                    let o = if dense { Out::Dense { c: &mut y, ldc: n } } else { Out::Padded { c: &mut y, ldc: n, wp, w, hp: h, h } };
                    int16::gemm(Isa::Avx512, rows, p16.int16().unwrap(), segments, o, &ep, &mut acc);
                }
                t16 = t16.min(t.elapsed().as_secs_f64());
                let t = Instant::now();
                for _ in 0..reps {
                    let rows = QRows { data: &q8, lda: c, m: rows_n, taps: &taps, scale: &s8, rows_per_scale: rps };
                    let o = if dense { Out::Dense { c: &mut y, ldc: n } } else { Out::Padded { c: &mut y, ldc: n, wp, w, hp: h, h } };
                    super::gemm(Isa::Avx512, rows, p8.int8().unwrap(), segments, o, &ep, &mut acc);
                }
                t8 = t8.min(t.elapsed().as_secs_f64());
            }
            let shape = if dense { format!("dense {w}x{c}→{n}") } else { format!("{h}x{w} {c}→{n} 3x3") };
            println!("{shape}: int16 VNNI {:.1} GMAC/s, int8 VNNI {:.1} GMAC/s ({:.2}×)", macs / t16 / 1e9, macs / t8 / 1e9, t16 / t8);
            if narrow {
                println!("  int8 narrow panel: {:.1} GMAC/s with it, {:.1} without ({:.2}×)", macs / t8 / 1e9, macs / t8w / 1e9, t8w / t8);
            }
        }
    }

    #[test]
    fn a_padded_map_stores_zero_as_the_offset_byte_and_each_image_has_its_own_scale() {
        let (b, h, w, c, p) = (2, 3, 4, 5, 1);
        let mut x = values(b * h * w * c, 11);
        for v in &mut x[h * w * c..] {
            *v *= 50.0;
        }
        let (hp, wp) = (h + 2 * p, w + 2 * p);
        for relu in [false, true] {
            for isa in isas() {
                let mut out = vec![7u8; b * hp * wp * c];
                let mut scale = vec![0.0f32; b];
                pad_map(isa, &x, b, h, w, c, p, relu, &mut out, &mut scale);
                for img in 0..b {
                    let src = &x[img * h * w * c..(img + 1) * h * w * c];
                    let max = src.iter().fold(0.0f32, |m, &v| m.max(if relu { v.max(0.0) } else { v.abs() }));
                    assert_eq!(scale[img], max / 127.0, "image {img}: its own scale");
                    for y in 0..hp {
                        for xx in 0..wp {
                            for ch in 0..c {
                                let got = out[((img * hp + y) * wp + xx) * c + ch];
                                let inside = (p..p + h).contains(&y) && (p..p + w).contains(&xx);
                                if inside {
                                    let v = src[((y - p) * w + xx - p) * c + ch];
                                    let v = if relu { v.max(0.0) } else { v };
                                    let q = got as i32 - 128;
                                    assert!((q as f32 * scale[img] - v).abs() <= scale[img] * 0.5 + 1e-6, "{isa:?} {img} ({y},{xx},{ch}): {q} vs {v}");
                                } else {
                                    assert_eq!(got, ZERO, "border ({y},{xx},{ch}) holds the zero byte");
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}
