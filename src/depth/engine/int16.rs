//! [`Precision::Int16`](super::Precision::Int16): the engine's matrix
//! products `C = ε(A·W)` on 16-bit integers with exact 32-bit sums.
//!
//! # Quantization
//!
//! - `W [k, n]`: symmetric per output column, `s_w[j] = max_k |W[k, j]| / Q_W`,
//!   `q_w = round(W / s_w) ∈ [−Q_W, Q_W]` ([`QWeights::pack`], once).
//! - `A`: symmetric, `s_a = max |a| / Q_A`, `q_a = round(a / s_a) ∈ [−Q_A, Q_A]`,
//!   over one *row* for dense layers and im2col rows ([`quantize_rows`]:
//!   one token or one output pixel), over one *image* for the implicit-GEMM
//!   convolutions ([`pad_map`]: every row of an image shares the scale).
//!   Either way a row's scale is a function of its own image only, so the
//!   engine's invariant holds: a frame's result does not depend on the other
//!   frames in the batch (see [`super::gemm`]).
//! - `round` is round-half-to-even of the f32 product `v·(Q/max)`; a zero (or
//!   non-finite) maximum gives scale 0 and all-zero integers.
//!
//! # Product and epilogue
//!
//! `acc[i, j] = Σ_k q_a[i, k]·q_w[k, j]` in i32, then
//! `s = (acc as f32)·s_a[i]·s_w[j]` (two f32 products, in that order) and the
//! unchanged f32 epilogue ([`super::gemm::store_rows`]: bias, activation,
//! LayerScale, accumulation).
//!
//! **No overflow:** `|acc| ≤ k·Q_A·Q_W`, so every `k ≤` [`K_MAX`]
//! `= ⌊(2³¹ − 1)/(Q_A·Q_W)⌋` is exact, whatever the order of the sums (each
//! partial sum is bounded the same way; a `vpmaddwd` pair is `≤ 2·Q_A·Q_W`).
//! Longer reductions are refused when the weights are packed ([`check_k`]).
//! Integer sums are exact, so the AVX-512 VNNI kernel
//! ([`super::avx512_int16`]), the AVX2 kernel ([`super::avx2_int16`]) and the
//! portable one here give the same bits on every CPU.
//!
//! # Layouts
//!
//! - Weights: per segment (tap) of `seg_len` rows, `⌈seg_len/2⌉` *pairs* of
//!   rows; panels of 32 (or 16) columns as `[pairs][width][2]` i16
//!   (`W[2p][j], W[2p+1][j]` adjacent), an odd segment's last pair and the
//!   columns past `n` zero.
//! - `A` ([`QRows`]): the layout of [`super::gemm::Rows`] in i16; pair `p` of
//!   segment `t` of row `i` is the two values at `i·lda + taps[t] + 2p`. An
//!   odd segment's last pair reads one value past the segment, which meets a
//!   zero weight (any integer times 0 is 0), so the buffer must hold it.

use super::gemm::{Epilogue, MR, NR, Out, Rows, for_each_block, panels};
use super::isa::Isa;
use super::ops::{grow, multiversion, pad_image_with};

/// Bits of an activation integer (sign included): `Q_A = 2¹¹ − 1`.
pub const A_BITS: u32 = 12;
/// Bits of a weight integer (sign included): `Q_W = 2⁹ − 1`.
pub const W_BITS: u32 = 10;
/// Largest activation integer `Q_A`.
pub const QMAX_A: i32 = (1 << (A_BITS - 1)) - 1;
/// Largest weight integer `Q_W`.
pub const QMAX_W: i32 = (1 << (W_BITS - 1)) - 1;
/// Longest reduction whose i32 sum cannot overflow: `k·Q_A·Q_W ≤ 2³¹ − 1`
/// (2053 for 12-bit activations and 10-bit weights; the navigation model's
/// longest is the 588 of its patch embedding).
pub const K_MAX: usize = (i32::MAX as i64 / (QMAX_A as i64 * QMAX_W as i64)) as usize;

/// `Ok` when a reduction of length `k` fits the i32 accumulators
/// (`k ≤` [`K_MAX`]); else the message a user sees.
pub fn check_k(k: usize) -> Result<(), String> {
    if k <= K_MAX {
        Ok(())
    } else {
        Err(format!(
            "precision = \"int16\" sums at most {K_MAX} products exactly ({A_BITS}-bit activations × {W_BITS}-bit weights in i32); this model has a layer with k = {k} (use \"f32\" or \"bf16\")"
        ))
    }
}

/// `(s, 1/s)` for the symmetric scale `s = max/q` of values with `max|v| = max`;
/// `(0, 0)` when `max` is 0 or not finite.
#[inline(always)]
pub(super) fn scale_of(max: f32, q: i32) -> (f32, f32) {
    if max > 0.0 && max.is_finite() { (max / q as f32, q as f32 / max) } else { (0.0, 0.0) }
}

/// `round_half_even(v·inv)` clamped to `[−q, q]` (NaN → 0), for `q < 2²²`.
///
/// The rounding is the 1.5·2²³ trick (adding it leaves the integer in the
/// low mantissa bits, rounded to nearest even by the f32 addition itself),
/// so there is no float → int conversion and the loops over it vectorise.
#[inline(always)]
pub(super) fn quantize(v: f32, inv: f32, q: i32) -> i16 {
    const MAGIC: f32 = 12_582_912.0; // 1.5·2²³
    let x = v * inv;
    let x = if x.is_nan() { 0.0 } else { x.clamp(-q as f32, q as f32) };
    ((x + MAGIC).to_bits() as i32).wrapping_sub(MAGIC.to_bits() as i32) as i16
}

/// `max(max f(v), 0)` over `v` (NaN ignored), in eight independent lanes so
/// the loop vectorises: lane `l` keeps the running maximum of values
/// `l, l + 8, …` (the remainder goes to lane 0), then the lanes are folded.
#[inline(always)]
fn lane_max(v: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    let mut lanes = [0.0f32; 8];
    let chunks = v.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for (m, &x) in lanes.iter_mut().zip(c) {
            let a = f(x);
            *m = if a > *m { a } else { *m };
        }
    }
    for &x in rest {
        let a = f(x);
        lanes[0] = if a > lanes[0] { a } else { lanes[0] };
    }
    lanes.iter().fold(0.0f32, |m, &x| if x > m { x } else { m })
}

/// `max |v|` over `v` (NaN ignored).
#[inline(always)]
pub(super) fn max_abs(v: &[f32]) -> f32 {
    lane_max(v, f32::abs)
}

/// `max(max v, 0)` over `v` (NaN ignored): the largest value after a ReLU.
#[inline(always)]
pub(super) fn max_relu(v: &[f32]) -> f32 {
    lane_max(v, |x| x)
}

/// Column-quantized weights (see the module docs).
#[derive(Debug, Clone)]
pub struct QWeights {
    /// Columns `n`.
    pub n: usize,
    /// Pairs per segment, `⌈seg_len/2⌉`.
    pub seg_pairs: usize,
    /// Pairs of the whole reduction, `segments·seg_pairs`.
    pub pairs: usize,
    /// Panels `[pairs][width][2]`, width 32 or (last ≤ 16 columns) 16.
    panels: Vec<i16>,
    /// `s_w[j]` for every panel column (0 past `n`).
    scale: Vec<f32>,
    /// The last panel again, as *quads* of pairs, when it has at most
    /// [`NARROW`] columns and the segments an even number of pairs (else
    /// empty): `[pairs/2][8][2][2]`, so lane `2j + e` of quad `Q`'s 16 i32
    /// lanes holds pair `2Q + e` of column `j` ([`Self::narrow`]).
    narrow: Vec<i16>,
}

/// Columns of a narrow panel ([`QWeights::narrow`]): half a 16-lane vector,
/// so two pairs of each column fill one.
pub const NARROW: usize = 8;

/// The narrow copy of both integer precisions (`QWeights::narrow`,
/// `int8::QWeights8::narrow`): the last panel of `packed` (panels of
/// [`panels`]`(n, g·groups)`, `[groups][width][g]`, a group = `g` integers
/// of one column: a pair of i16 or a quad of i8 weights) rearranged as
/// `[groups/2][NARROW][2][g]` — group `2P + e` of column `j` at lane
/// `2j + e` of block `P` — when that panel has at most [`NARROW`] columns
/// and every segment an even number of groups (`seg_groups`), else empty.
///
/// Invariant: the same integers, so a kernel adding lanes `2j` and `2j + 1`
/// gets column `j`'s exact sum.
pub(super) fn narrow_copy<T: Copy + Default>(packed: &[T], n: usize, groups: usize, seg_groups: usize, g: usize) -> Vec<T> {
    match panels(n, g * groups).last() {
        Some(last) if last.cols <= NARROW && seg_groups % 2 == 0 => {
            let panel = &packed[last.off..last.off + groups * g * last.width];
            let mut narrow = vec![T::default(); groups * g * NARROW];
            for p in 0..groups {
                for j in 0..last.cols {
                    for v in 0..g {
                        narrow[((p / 2) * NARROW + j) * 2 * g + (p % 2) * g + v] = panel[(p * last.width + j) * g + v];
                    }
                }
            }
            narrow
        }
        _ => Vec::new(),
    }
}

impl QWeights {
    /// Packs row-major `w [segments·seg_len, n]`.
    ///
    /// Invariant: panel `p` of [`super::gemm::panels`]`(n, 2·pairs)` lies at its
    /// `off`, the offset the kernels' [`super::gemm::for_each_block!`] reads it
    /// from; columns past `n` and an odd segment's last pair are zero.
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
        let seg_pairs = seg_len.div_ceil(2);
        let pairs = segments * seg_pairs;
        let total: usize = panels(n, 1).map(|p| p.width).sum();
        let mut scale = vec![0.0f32; total];
        let mut inv = vec![0.0f32; total];
        for j in 0..n {
            let max = (0..k).fold(0.0f32, |m, kk| m.max(w[kk * n + j].abs()));
            (scale[j], inv[j]) = scale_of(max, QMAX_W);
        }
        let mut packed = vec![0i16; pairs * 2 * total];
        for pn in panels(n, 2 * pairs) {
            let (j0, width) = (pn.j0, pn.width);
            let panel = &mut packed[pn.off..pn.off + pairs * 2 * width];
            for t in 0..segments {
                for e in 0..seg_len {
                    let p = t * seg_pairs + e / 2;
                    let row = &w[(t * seg_len + e) * n..][..n];
                    for j in 0..pn.cols {
                        panel[(p * width + j) * 2 + e % 2] = quantize(row[j0 + j], inv[j0 + j], QMAX_W);
                    }
                }
            }
        }
        // The narrow copy of a last panel of ≤ 8 columns (its 16-column
        // panel read pair by pair leaves half of every vector zero).
        let narrow = narrow_copy(&packed, n, pairs, seg_pairs, 2);
        Self { n, seg_pairs, pairs, panels: packed, scale, narrow }
    }

    /// The last panel as quads of pairs (see the field), or `None`: when
    /// `Some`, quad `Q` (pairs `2Q`, `2Q + 1`, never split by a segment) is
    /// the 32 i16 at `32·Q`, lane `2j + e` (i32 lanes) holding pair `2Q + e`
    /// of column `j < 8` and the lanes past the last column zero.
    ///
    /// Invariant: the same integers as the last panel, rearranged, so a
    /// kernel summing a row's lanes `2j` and `2j + 1` gets its column `j`'s
    /// exact sum.
    pub(super) fn narrow(&self) -> Option<&[i16]> {
        (!self.narrow.is_empty()).then_some(&self.narrow[..])
    }

    /// The panel of `width` columns starting at i16 offset `off`.
    pub(super) fn panel(&self, off: usize, width: usize) -> &[i16] {
        &self.panels[off..off + self.pairs * 2 * width]
    }

    /// `s_w[j0..j0 + width]`.
    pub(super) fn scales(&self, j0: usize, width: usize) -> &[f32] {
        &self.scale[j0..j0 + width]
    }

    /// The same panels without the narrow copy (the kernels then read the
    /// last panel pair by pair): the A/B of `int16_kernel_timing`.
    #[cfg(test)]
    pub(super) fn without_narrow(&self) -> Self {
        Self { narrow: Vec::new(), ..self.clone() }
    }

    /// The integer weight `q_w[kk, j]` of reduction row `kk` (segment-major, as packed).
    ///
    /// Invariant: reads the layout [`Self::pack`] wrote (the same panel walk).
    ///
    /// # Panics
    /// If `j` lies past the last panel.
    pub fn q(&self, seg_len: usize, kk: usize, j: usize) -> i16 {
        let (t, e) = (kk / seg_len, kk % seg_len);
        let p = t * self.seg_pairs + e / 2;
        let pn = panels(self.n, 2 * self.pairs).find(|pn| j < pn.j0 + pn.width).expect("int16 weights: column past the panels");
        self.panels[pn.off + (p * pn.width + j - pn.j0) * 2 + e % 2]
    }

    /// The column scale `s_w[j]`.
    pub fn scale(&self, j: usize) -> f32 {
        self.scale[j]
    }
}

/// Quantized `A` rows: [`Rows`] in integers `T` (i16 here, u8 for
/// [`super::int8`]) and the row scales, row `i`'s being
/// `scale[i / rows_per_scale]` (1 for dense rows, an image's rows for a
/// convolution).
#[derive(Debug, Clone, Copy)]
pub struct QRows<'a, T = i16> {
    /// The integers.
    pub data: &'a [T],
    /// Row stride.
    pub lda: usize,
    /// Rows.
    pub m: usize,
    /// Segment offsets (as [`Rows::taps`]).
    pub taps: &'a [usize],
    /// `s_a` per group of rows.
    pub scale: &'a [f32],
    /// Rows per scale.
    pub rows_per_scale: usize,
}

impl<T> QRows<'_, T> {
    /// `s_a` of row `i`.
    #[inline(always)]
    pub fn row_scale(&self, i: usize) -> f32 {
        self.scale[i / self.rows_per_scale]
    }

    /// `s_a` of rows `i0 .. i0 + out.len()` ([`QRows::row_scale`] of each),
    /// with one division for all of them (the kernels take a row block's
    /// scales once, not once per row and panel).
    #[inline(always)]
    pub fn row_scales(&self, i0: usize, out: &mut [f32]) {
        let (mut g, mut r) = (i0 / self.rows_per_scale, i0 % self.rows_per_scale);
        // The two common cases as a copy and a fill: dense rows (a scale
        // each) and a block inside one image.
        if self.rows_per_scale == 1 {
            out.copy_from_slice(&self.scale[i0..i0 + out.len()]);
            return;
        }
        if r + out.len() <= self.rows_per_scale {
            out.fill(self.scale[g]);
            return;
        }
        for s in out {
            *s = self.scale[g];
            r += 1;
            if r == self.rows_per_scale {
                (g, r) = (g + 1, 0);
            }
        }
    }
}

/// The one row quantizer of both integer precisions: dense rows
/// `a[i·lda..i·lda + k]` → `out [m][kp]` (`kp ≥ k`, the pad `zero`) with one
/// scale per row (`max|a|` of the row over `q`) into `scale [m]`; `store(v,
/// inv)` turns a value and its row's inverse scale into the stored integer.
///
/// Rows go in groups of up to 32, each step over the whole group before
/// the next (maxima, then scales, then integers), so the scales' divisions
/// vectorise across rows and no row waits for the one before; each row
/// still sees the operations of one row at a time. `#[inline(always)]` (as
/// `store`, an `#[inline(always)]` closure), so it compiles inside each
/// multiversioned caller with its target features.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn quantize_rows_with<T: Copy>(a: &[f32], lda: usize, m: usize, k: usize, kp: usize, q: i32, zero: T, store: impl Fn(f32, f32) -> T, out: &mut [T], scale: &mut [f32]) {
    const G: usize = 32;
    let (mut max, mut inv) = ([0.0f32; G], [0.0f32; G]);
    for g0 in (0..m).step_by(G) {
        let g = G.min(m - g0);
        for (r, mx) in max.iter_mut().enumerate().take(g) {
            *mx = max_abs(&a[(g0 + r) * lda..(g0 + r) * lda + k]);
        }
        for r in 0..g {
            (scale[g0 + r], inv[r]) = scale_of(max[r], q);
        }
        for (r, &iv) in inv.iter().enumerate().take(g) {
            let i = g0 + r;
            let row = &a[i * lda..i * lda + k];
            let dst = &mut out[i * kp..(i + 1) * kp];
            for (o, &v) in dst.iter_mut().zip(row) {
                *o = store(v, iv);
            }
            // Tested first: `fill` alone was a `memset` call per row, and
            // most rows have no pad.
            if kp > k {
                dst[k..].fill(zero);
            }
        }
    }
}

/// The one per-image quantizer of both integer precisions: pads `x [b, h,
/// w, c]` by `p` on every side into `out [b, h+2p, w+2p, c]` (border `zero`;
/// `max(x, 0)` first when `relu`), one scale per image (`max` over the
/// image's values, over `q`) into `scale [b]`, each value stored by
/// `store(v, inv)`. `#[inline(always)]`, as [`quantize_rows_with`].
///
/// Invariant: an image's scale and integers depend on that image alone
/// (the batch does not matter), and every value of `out`'s `b` images is
/// written once (`pad_image_with`: border, quantized interior).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn pad_map_with<T: Copy>(x: &[f32], b: usize, h: usize, w: usize, c: usize, p: usize, relu: bool, q: i32, zero: T, store: impl Fn(f32, f32) -> T, out: &mut [T], scale: &mut [f32]) {
    let size = (h + 2 * p) * (w + 2 * p) * c;
    for img in 0..b {
        let src = &x[img * h * w * c..(img + 1) * h * w * c];
        let (s, inv) = scale_of(if relu { max_relu(src) } else { max_abs(src) }, q);
        scale[img] = s;
        pad_image_with(&mut out[img * size..(img + 1) * size], zero, h, w, c, p, #[inline(always)] |y, dst| {
            let from = &src[y * w * c..(y + 1) * w * c];
            if relu {
                for (o, &v) in dst.iter_mut().zip(from) {
                    *o = store(v.max(0.0), inv);
                }
            } else {
                for (o, &v) in dst.iter_mut().zip(from) {
                    *o = store(v, inv);
                }
            }
        });
    }
}

multiversion! {
    /// Dense rows `a[i·lda..i·lda + k]` → `out [m][kp]` (`kp = k` rounded up
    /// to even, the pad zero) with one scale per row into `scale [m]`
    /// ([`quantize_rows_with`]).
    pub fn quantize_rows_into(a: &[f32], lda: usize, m: usize, k: usize, out: &mut [i16], scale: &mut [f32]) {
        quantize_rows_with(a, lda, m, k, k.next_multiple_of(2), QMAX_A, 0, #[inline(always)] |v, inv| quantize(v, inv, QMAX_A), out, scale);
    }
}

/// [`quantize_rows_into`] into growing buffers; returns the rows (`lda = kp`, one scale per row).
///
/// # Panics
/// If `a` is not dense (`taps ≠ [0]`) or shorter than its rows.
pub fn quantize_rows<'a>(isa: Isa, a: &Rows<f32>, k: usize, out: &'a mut Vec<i16>, scale: &'a mut Vec<f32>) -> QRows<'a> {
    assert_eq!(a.taps, [0], "int16: segmented rows are quantized per image (pad_map)");
    assert!(a.m == 0 || a.data.len() >= (a.m - 1) * a.lda + k, "int16: A is shorter than {} rows of {k}", a.m);
    let kp = k.next_multiple_of(2);
    grow(out, a.m * kp);
    grow(scale, a.m);
    quantize_rows_into(isa, a.data, a.lda, a.m, k, &mut out[..a.m * kp], &mut scale[..a.m]);
    QRows { data: &out[..a.m * kp], lda: kp, m: a.m, taps: &[0], scale: &scale[..a.m], rows_per_scale: 1 }
}

multiversion! {
    /// Zero-pads `x [b, h, w, c]` by `p` on every side into the integers
    /// `out [b, h+2p, w+2p, c]` (`max(x, 0)` first when `relu`), one scale per
    /// image into `scale [b]` ([`pad_map_with`]: an image's integers depend
    /// on that image alone).
    pub fn pad_map(x: &[f32], b: usize, h: usize, w: usize, c: usize, p: usize, relu: bool, out: &mut [i16], scale: &mut [f32]) {
        pad_map_with(x, b, h, w, c, p, relu, QMAX_A, 0, #[inline(always)] |v, inv| quantize(v, inv, QMAX_A), out, scale);
    }
}

/// `C = ε(A·W)` on the integers (see the module docs): the AVX-512 VNNI
/// kernel where it runs and `isa` is [`Isa::Avx512`] or [`Isa::Amx`], else
/// the AVX2 kernel where AVX2 runs and `isa` is not [`Isa::Portable`], else
/// the portable one (the same bits from all three).
///
/// # Panics
/// If `A` is too short for its rows (each segment read as `2·seg_pairs`
/// values), the taps do not match the weights' segments, or `C` is too short.
pub fn gemm(isa: Isa, a: QRows, w: &QWeights, segments: usize, mut out: Out, ep: &Epilogue, acc: &mut Vec<f32>) {
    assert_eq!(a.taps.len(), segments, "int16 gemm: {} taps for {segments} weight segments", a.taps.len());
    if a.m == 0 {
        return;
    }
    let last = a.taps.iter().max().copied().unwrap_or(0) + 2 * w.seg_pairs;
    assert!(a.data.len() >= (a.m - 1) * a.lda + last, "int16 gemm: A is shorter than {} rows at stride {}", a.m, a.lda);
    assert!(a.rows_per_scale > 0 && a.scale.len() > (a.m - 1) / a.rows_per_scale, "int16 gemm: a scale per group of {} rows", a.rows_per_scale);
    super::gemm::check_out(a.m, w.n, &mut out, ep);
    grow(acc, MR * NR);
    if matches!(isa, Isa::Avx512 | Isa::Amx) && super::avx512_int16::available() {
        // SAFETY: AVX-512 VNNI runs here (checked); the buffers were checked above.
        unsafe { super::avx512_int16::blocked(a, w, out, ep, &mut acc[..MR * NR]) };
    } else if isa != Isa::Portable && super::isa::avx2_available() {
        // SAFETY: AVX2 runs here (checked); the buffers were checked above.
        unsafe { super::avx2_int16::blocked(a, w, out, ep, &mut acc[..MR * NR]) };
    } else {
        blocked_portable(a, w, out, ep, &mut acc[..MR * NR]);
    }
}

/// The portable product ([`super::gemm::for_each_block!`]): `12 × 32`
/// blocks of i32 sums, pair by pair in the order of the taps, dequantized as
/// the AVX2 kernel does, `(acc as f32)·s_a·s_w`.
fn blocked_portable(a: QRows, w: &QWeights, mut out: Out, ep: &Epilogue, acc: &mut [f32]) {
    for_each_block!(a.m, w.n, 2 * w.pairs, acc, &mut out, ep, |blk| {
        let (i0, rows, width) = (blk.i0, blk.rows, blk.panel.width);
        let panel = w.panel(blk.panel.off, width);
        let mut block = [[0i32; NR]; MR];
        let mut p = 0;
        for &tap in a.taps {
            for e in 0..w.seg_pairs {
                let brow = &panel[p * 2 * width..(p + 1) * 2 * width];
                for (r, row) in block.iter_mut().enumerate().take(rows) {
                    let at = (i0 + r) * a.lda + tap + 2 * e;
                    let (a0, a1) = (a.data[at] as i32, a.data[at + 1] as i32);
                    for (x, b) in row[..width].iter_mut().zip(brow.chunks_exact(2)) {
                        *x += a0 * b[0] as i32 + a1 * b[1] as i32;
                    }
                }
                p += 1;
            }
        }
        let sw = w.scales(blk.panel.j0, width);
        let mut sa = [0.0f32; MR];
        a.row_scales(i0, &mut sa[..rows]);
        for ((r, row), &sa) in block.iter().enumerate().take(rows).zip(&sa) {
            for ((o, &x), &s) in acc[r * NR..r * NR + width].iter_mut().zip(&row[..width]).zip(sw) {
                *o = x as f32 * sa * s;
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::super::Precision;
    use super::super::gemm::{Act, GemmScratch, PackedWeights, gemm};
    use super::super::math;
    use super::*;

    fn values(n: usize, seed: u32) -> Vec<f32> {
        (0..n).map(|i| (((i as u32).wrapping_mul(2654435761).wrapping_add(seed.wrapping_mul(40503)) >> 8) % 2001) as f32 / 1000.0 - 1.0).collect()
    }

    /// The kernels to compare: portable, AVX2 and AVX-512 (VNNI where it
    /// runs, else the AVX2 kernel again) where they run.
    fn isas() -> Vec<Isa> {
        [Isa::Portable, Isa::Avx2, Isa::Avx512].into_iter().filter(|i| i.is_available()).collect()
    }

    /// `act(s + b)·scale`, accumulated or not, in f64.
    fn epilogue(s: f64, j: usize, ep: &Epilogue, c0: f64) -> f64 {
        let v = s + ep.bias.map_or(0.0, |b| b[j] as f64);
        let v = match ep.act {
            Act::Identity => v,
            Act::Relu => v.max(0.0),
            Act::Gelu => math::gelu(v as f32) as f64,
        };
        let v = v * ep.scale.map_or(1.0, |s| s[j] as f64);
        if ep.accumulate { c0 + v } else { v }
    }

    /// The bound on `|C − C_f64|` from quantization (see the module docs):
    /// with `a = â + δa`, `|δa| ≤ Δa/2` and `w = ŵ + δw`, `|δw| ≤ Δw/2`,
    /// `|Σ a·w − Σ â·ŵ| ≤ Σ_k (|a_k|·Δw/2 + |w_k|·Δa/2 + Δa·Δw/4)` (1 % slack for
    /// the f32 `v·(Q/max)` before rounding), times the activation's Lipschitz
    /// constant (GELU: 1.13) and `|scale|`, plus the f32 rounding of the
    /// dequantization and epilogue (≤ 1e-5·(1 + |C|)).
    #[allow(clippy::too_many_arguments)]
    fn bound(abs_a: f64, abs_w: f64, k: usize, da: f64, dw: f64, j: usize, ep: &Epilogue, want: f64) -> f64 {
        let e = 1.01 * (abs_a * dw / 2.0 + abs_w * da / 2.0 + k as f64 * da * dw / 4.0);
        let lip = if ep.act == Act::Gelu { 1.13 } else { 1.0 };
        lip * ep.scale.map_or(1.0, |s| s[j].abs() as f64) * e + 1e-5 * (1.0 + want.abs())
    }

    /// Checks `c` against the f64 product of dense rows `a [m, k]` and `w [k, n]`.
    #[allow(clippy::too_many_arguments)]
    fn check_dense(what: &str, a: &[f32], m: usize, k: usize, w: &[f32], n: usize, ep: &Epilogue, c0: &[f32], c: &[f32]) {
        let dw: Vec<f64> = (0..n).map(|j| (0..k).fold(0.0f64, |x, kk| x.max(w[kk * n + j].abs() as f64)) / QMAX_W as f64).collect();
        for i in 0..m {
            let row = &a[i * k..(i + 1) * k];
            let da = row.iter().fold(0.0f64, |x, v| x.max(v.abs() as f64)) / QMAX_A as f64;
            for j in 0..n {
                let (mut s, mut abs_w) = (0.0f64, 0.0f64);
                let abs_a: f64 = row.iter().map(|v| v.abs() as f64).sum();
                for kk in 0..k {
                    s += row[kk] as f64 * w[kk * n + j] as f64;
                    abs_w += w[kk * n + j].abs() as f64;
                }
                let want = epilogue(s, j, ep, c0[i * n + j] as f64);
                let tol = bound(abs_a, abs_w, k, da, dw[j], j, ep, want);
                let got = c[i * n + j] as f64;
                assert!((got - want).abs() <= tol, "{what} [{i},{j}]: {got} vs {want} (bound {tol})");
            }
        }
    }

    #[test]
    fn the_int16_product_is_within_its_quantization_bound_of_a_double_precision_product() {
        for isa in isas() {
            for &(m, k, n) in &[(1, 1, 1), (5, 3, 17), (13, 41, 33), (26, 128, 96), (37, 70, 16), (64, 33, 65), (7, 588, 64)] {
                let mut a = values(m * k, 1);
                // Rows of very different magnitudes: each has its own scale.
                for (i, v) in a.iter_mut().enumerate() {
                    *v *= [1.0, 30.0, 0.01][(i / k) % 3];
                }
                let w = values(k * n, 2);
                let (bias, scale, c0) = (values(n, 3), values(n, 4), values(m * n, 5));
                let packed = PackedWeights::new(&w, k, n, isa, Precision::Int16);
                for ep in [
                    Epilogue::default(),
                    Epilogue::bias_act(&bias, Act::Relu),
                    Epilogue { bias: Some(&bias), act: Act::Gelu, scale: Some(&scale), accumulate: true },
                ] {
                    let mut c = c0.clone();
                    gemm(isa, Rows { data: &a, lda: k, m, taps: &[0] }, &packed, Out::Dense { c: &mut c, ldc: n }, &ep, &mut GemmScratch::default());
                    check_dense(&format!("{isa:?} {m}x{k}x{n} {ep:?}"), &a, m, k, &w, n, &ep, &c0, &c);
                }
            }
        }
    }

    #[test]
    fn the_largest_sums_do_not_overflow() {
        // Every integer at its largest magnitude: |acc| = K_MAX·Q_A·Q_W ≤ 2³¹ − 1.
        let (m, k, n) = (3, K_MAX, 16);
        let a: Vec<f32> = (0..m * k).map(|i| if i / k == 1 { -1.0 } else { 1.0 }).collect();
        let w = vec![1.0f32; k * n];
        for isa in isas() {
            let packed = PackedWeights::new(&w, k, n, isa, Precision::Int16);
            let mut c = vec![0.0; m * n];
            gemm(isa, Rows { data: &a, lda: k, m, taps: &[0] }, &packed, Out::Dense { c: &mut c, ldc: n }, &Epilogue::default(), &mut GemmScratch::default());
            for (i, row) in c.chunks(n).enumerate() {
                let want = if i == 1 { -(k as f32) } else { k as f32 };
                assert!(row.iter().all(|&v| (v - want).abs() <= 1e-5 * k as f32), "{isa:?} row {i}: {row:?} vs {want}");
            }
        }
        assert!(K_MAX as i64 * QMAX_A as i64 * QMAX_W as i64 <= i32::MAX as i64);
        assert!((K_MAX as i64 + 1) * QMAX_A as i64 * QMAX_W as i64 > i32::MAX as i64);
    }

    #[test]
    fn reductions_that_could_overflow_are_refused_when_packing() {
        let n = 2;
        let ok = PackedWeights::from_out_in(&vec![0.5; n * K_MAX], n, 1, K_MAX, Isa::Portable, Precision::Int16);
        assert!(ok.is_ok());
        // Three taps of (K_MAX + 2)/3 values: the whole reduction counts.
        let seg = K_MAX.div_ceil(3) + 1;
        let err = PackedWeights::from_out_in(&vec![0.5; n * 3 * seg], n, 3, seg, Isa::Portable, Precision::Int16).unwrap_err().to_string();
        assert!(err.contains("int16") && err.contains(&format!("k = {}", 3 * seg)) && err.contains(&K_MAX.to_string()), "{err}");
        // f32 and bf16 have no such limit.
        assert!(PackedWeights::from_out_in(&vec![0.5; n * 3 * seg], n, 3, seg, Isa::Portable, Precision::Bf16).is_ok());
        let panicked = std::panic::catch_unwind(|| QWeights::pack(&vec![0.5; (K_MAX + 1) * n], 1, K_MAX + 1, n));
        assert!(panicked.is_err(), "packing past K_MAX panics (callers check first)");
    }

    /// `(x, integers, scales, taps, (b, h, w, c, wp))` of [`conv_case`].
    type ConvCase = (Vec<f32>, Vec<i16>, Vec<f32>, Vec<usize>, (usize, usize, usize, usize, usize));

    /// Three 5 × 6 images of 9 channels, magnitudes ×1, ×40, ×0.02, as a 3 × 3
    /// same-size conv: `(pad_map output, scales, taps, padded sizes)`.
    fn conv_case(relu: bool) -> ConvCase {
        let (b, h, w, c) = (3usize, 5usize, 6usize, 9usize);
        let (hp, wp) = (h + 2, w + 2);
        let mut x = values(b * h * w * c, 21);
        for (i, v) in x.iter_mut().enumerate() {
            *v *= [1.0, 40.0, 0.02][i / (h * w * c)];
        }
        let mut q = vec![0i16; b * hp * wp * c + 3 * wp * c + 2];
        let mut s = vec![0.0; b];
        pad_map(Isa::Portable, &x, b, h, w, c, 1, relu, &mut q[..b * hp * wp * c], &mut s);
        let taps: Vec<usize> = (0..3).map(|ky| ky * wp * c).collect();
        (x, q, s, taps, (b, h, w, c, wp))
    }

    #[test]
    fn conv_rows_use_their_images_scale_and_do_not_depend_on_the_batch() {
        let (x, q, s, taps, (b, h, w, c, wp)) = conv_case(true);
        let hp = h + 2;
        let n = 20;
        let wt = values(9 * c * n, 22);
        let bias = values(n, 23);
        let ep = Epilogue::bias_act(&bias, Act::Relu);
        let seg = 3 * c; // odd (27): the last pair reads one value past the segment
        for isa in isas() {
            let packed = PackedWeights::segmented(&wt, 3, seg, n, isa, Precision::Int16);
            let qw = packed.int16().unwrap();
            let mut stacked = vec![f32::NAN; b * h * w * n];
            let rows = QRows { data: &q, lda: c, m: b * hp * wp, taps: &taps, scale: &s, rows_per_scale: hp * wp };
            super::gemm(isa, rows, qw, 3, Out::Padded { c: &mut stacked, ldc: n, wp, w, hp, h }, &ep, &mut Vec::new());
            for img in 0..b {
                let mut alone = vec![f32::NAN; h * w * n];
                let rows = QRows { data: &q[img * hp * wp * c..], lda: c, m: h * wp, taps: &taps, scale: &s[img..], rows_per_scale: hp * wp };
                super::gemm(isa, rows, qw, 3, Out::Padded { c: &mut alone, ldc: n, wp, w, hp: h, h }, &ep, &mut Vec::new());
                assert_eq!(alone, stacked[img * h * w * n..(img + 1) * h * w * n], "{isa:?}: image {img} alone differs from the stack");
                // Against f64 on the unquantized (ReLU'd) image, bound as for dense rows.
                let src = &x[img * h * w * c..(img + 1) * h * w * c];
                let da = src.iter().fold(0.0f64, |m, &v| m.max(v.max(0.0) as f64)) / QMAX_A as f64;
                for y in 0..h {
                    for xx in 0..w {
                        for j in 0..n {
                            let (mut sum, mut abs_a, mut abs_w) = (0.0f64, 0.0f64, 0.0f64);
                            for ky in 0..3 {
                                for kx in 0..3 {
                                    for ch in 0..c {
                                        let (yy, xs) = (y + ky, xx + kx);
                                        let v = if (1..=h).contains(&yy) && (1..=w).contains(&xs) { src[((yy - 1) * w + xs - 1) * c + ch].max(0.0) as f64 } else { 0.0 };
                                        let wv = wt[((ky * 3 + kx) * c + ch) * n + j] as f64;
                                        sum += v * wv;
                                        abs_a += v.abs();
                                        abs_w += wv.abs();
                                    }
                                }
                            }
                            let dw = (0..9 * c).fold(0.0f64, |m, kk| m.max(wt[kk * n + j].abs() as f64)) / QMAX_W as f64;
                            let want = epilogue(sum, j, &ep, 0.0);
                            let tol = bound(abs_a, abs_w, 9 * c, da, dw, j, &ep, want);
                            let got = alone[(y * w + xx) * n + j] as f64;
                            assert!((got - want).abs() <= tol, "{isa:?} image {img} ({y},{xx},{j}): {got} vs {want} (bound {tol})");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn a_blocks_row_scales_are_its_rows_scales() {
        let scale: Vec<f32> = (0..7).map(|g| 1.0 + g as f32).collect();
        for rps in [1, 5, 12, 13] {
            let rows: QRows = QRows { data: &[], lda: 2, m: 0, taps: &[0], scale: &scale, rows_per_scale: rps };
            // Every block length up to MR, at every start that fits (one
            // scale per row, blocks inside one group and across groups).
            for len in (1..=12).filter(|&len| len <= 7 * rps) {
                for i0 in 0..=7 * rps - len {
                    let mut got = vec![0.0f32; len];
                    rows.row_scales(i0, &mut got);
                    let want: Vec<f32> = (i0..i0 + len).map(|i| rows.row_scale(i)).collect();
                    assert_eq!(got, want, "rows {i0}..{} with {rps} rows per scale", i0 + len);
                }
            }
        }
    }

    #[test]
    fn the_simd_kernels_and_the_portable_one_give_the_same_bits() {
        // AVX-512 only where its VNNI kernel runs: else it is the AVX2 kernel.
        let simd: Vec<Isa> = [Isa::Avx2, Isa::Avx512]
            .into_iter()
            .filter(|i| i.is_available() && (*i != Isa::Avx512 || super::super::avx512_int16::available()))
            .collect();
        for &(m, k, n) in &[(1, 3, 1), (13, 41, 33), (26, 128, 96), (37, 70, 16), (50, 588, 64), (23, 72, 8), (11, 9, 5), (24, 20, 40), (7, 4, 1), (25, 8, 3), (14, 136, 72)] {
            let a = values(m * k, 31);
            let w = values(k * n, 32);
            let (bias, scale, c0) = (values(n, 33), values(n, 34), values(m * n, 35));
            // Every epilogue step (bias, each activation, column scale, = and +=).
            let eps = [
                Epilogue::default(),
                Epilogue::bias_act(&bias, Act::Relu),
                Epilogue { bias: None, act: Act::Relu, scale: Some(&scale), accumulate: false },
                Epilogue { bias: Some(&bias), act: Act::Gelu, scale: Some(&scale), accumulate: true },
            ];
            for ep in &eps {
                let run = |isa: Isa| {
                    let packed = PackedWeights::new(&w, k, n, isa, Precision::Int16);
                    let mut c = c0.clone();
                    gemm(isa, Rows { data: &a, lda: k, m, taps: &[0] }, &packed, Out::Dense { c: &mut c, ldc: n }, ep, &mut GemmScratch::default());
                    c
                };
                // The AVX-512 kernel's narrow path serves a last panel of ≤ 8
                // columns when the pairs come in whole quads.
                let narrow = PackedWeights::new(&w, k, n, Isa::Portable, Precision::Int16).int16().expect("int16 panels").narrow().is_some();
                assert_eq!(narrow, n % 32 <= NARROW && n % 32 > 0 && k.div_ceil(2) % 2 == 0, "{m}x{k}x{n}: narrow panel");
                let p = run(Isa::Portable);
                for &isa in &simd {
                    let v = run(isa);
                    assert!(p.iter().zip(&v).all(|(x, y)| x.to_bits() == y.to_bits()), "{m}x{k}x{n} {:?}: {isa:?} and portable int16 differ", ep.act);
                }
            }
        }
        let (_, q, s, taps, (b, h, w, c, wp)) = conv_case(false);
        for n in [40, 8] {
            let wt = values(9 * c * n, 36);
            let (bias, c0) = (values(n, 37), values(b * h * w * n, 38));
            for ep in [Epilogue::default(), Epilogue { bias: Some(&bias), act: Act::Relu, scale: None, accumulate: true }] {
                let run = |isa: Isa| {
                    let packed = PackedWeights::segmented(&wt, 3, 3 * c, n, isa, Precision::Int16);
                    let mut out = c0.clone();
                    let rows = QRows { data: &q, lda: c, m: b * (h + 2) * wp, taps: &taps, scale: &s, rows_per_scale: (h + 2) * wp };
                    super::gemm(isa, rows, packed.int16().unwrap(), 3, Out::Padded { c: &mut out, ldc: n, wp, w, hp: h + 2, h }, &ep, &mut Vec::new());
                    out
                };
                let p = run(Isa::Portable);
                for &isa in &simd {
                    let v = run(isa);
                    assert!(p.iter().zip(&v).all(|(x, y)| x.to_bits() == y.to_bits()), "conv {n} columns {:?}: {isa:?} and portable int16 differ", ep.act);
                }
            }
        }
    }

    #[test]
    fn quantized_values_round_to_the_nearest_step_within_the_range() {
        let x = [0.0f32, 1.0, -1.0, 0.5, 1e-4, -0.2501];
        let (s, inv) = scale_of(1.0, QMAX_A);
        assert_eq!(s, 1.0 / QMAX_A as f32);
        let q: Vec<i16> = x.iter().map(|&v| quantize(v, inv, QMAX_A)).collect();
        assert_eq!(q, [0, QMAX_A as i16, -QMAX_A as i16, 1024, 0, -512]);
        assert_eq!(scale_of(0.0, QMAX_A), (0.0, 0.0));
        assert_eq!(scale_of(f32::INFINITY, QMAX_A), (0.0, 0.0));
        assert_eq!(quantize(f32::NAN, 1.0, QMAX_A), 0);
        assert_eq!(quantize(1e9, 1.0, QMAX_W), QMAX_W as i16);
    }
}

#[cfg(test)]
mod timing {
    use super::super::Precision;
    use super::super::gemm::{Act, GemmScratch, PackedWeights, gemm};
    use super::*;
    use std::time::Instant;

    /// Not a test: single-thread GMAC/s of the f32 and int16 AVX2 products
    /// (and the AVX-512 VNNI int16 one where it runs, for ≤ 8 columns with
    /// and without the narrow panel) on the decoder's 3 × 3 convolution
    /// shapes (ReLU epilogue), alternated five times, fastest of each kept:
    /// `cargo test --profile bench -p colonav --lib int16_kernel_timing -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn int16_kernel_timing() {
        for &(h, w, c, n) in &[(56usize, 56usize, 16usize, 16usize), (40, 40, 32, 32), (40, 40, 32, 16), (20, 20, 32, 32), (56, 56, 8, 8), (32, 32, 16, 8)] {
            let (hp, wp) = (h + 2, w + 2);
            let x: Vec<f32> = (0..h * w * c).map(|i| ((i * 7919) % 2001) as f32 / 1000.0 - 1.0).collect();
            let mut pf = vec![0.0f32; hp * wp * c + 4 * wp * c];
            for y in 0..h {
                pf[((y + 1) * wp + 1) * c..][..w * c].copy_from_slice(&x[y * w * c..(y + 1) * w * c]);
            }
            let taps: Vec<usize> = (0..3).map(|ky| ky * wp * c).collect();
            let wt: Vec<f32> = (0..9 * c * n).map(|i| ((i * 104729) % 2001) as f32 / 1000.0 - 1.0).collect();
            let bias = vec![0.1f32; n];
            let ep = Epilogue::bias_act(&bias, Act::Relu);
            let mut y = vec![0.0f32; h * w * n];
            let reps = 200;
            let macs = (h * wp * 9 * c * n * reps) as f64;
            let pw = PackedWeights::segmented(&wt, 3, 3 * c, n, Isa::Avx2, Precision::F32);
            let mut s = GemmScratch::default();
            let pq = PackedWeights::segmented(&wt, 3, 3 * c, n, Isa::Avx2, Precision::Int16);
            let mut q = vec![0i16; pf.len()];
            let mut sc = vec![0.0f32; 1];
            pad_map(Isa::Avx2, &x, 1, h, w, c, 1, false, &mut q[..hp * wp * c], &mut sc);
            let mut acc = Vec::new();
            let (mut tf, mut ti, mut tp, mut tv, mut tw) = (f64::MAX, f64::MAX, f64::MAX, f64::MAX, f64::MAX);
            let vnni = super::super::avx512_int16::available();
            let wide = pq.int16().unwrap().without_narrow();
            let narrow = pq.int16().unwrap().narrow().is_some();
            for _ in 0..5 {
                if vnni {
                    let t = Instant::now();
                    for _ in 0..reps {
                        let rows = QRows { data: &q, lda: c, m: h * wp, taps: &taps, scale: &sc, rows_per_scale: hp * wp };
                        super::gemm(Isa::Avx512, rows, pq.int16().unwrap(), 3, Out::Padded { c: &mut y, ldc: n, wp, w, hp: h, h }, &ep, &mut acc);
                    }
                    tv = tv.min(t.elapsed().as_secs_f64());
                }
                if vnni && narrow {
                    let t = Instant::now();
                    for _ in 0..reps {
                        let rows = QRows { data: &q, lda: c, m: h * wp, taps: &taps, scale: &sc, rows_per_scale: hp * wp };
                        super::gemm(Isa::Avx512, rows, &wide, 3, Out::Padded { c: &mut y, ldc: n, wp, w, hp: h, h }, &ep, &mut acc);
                    }
                    tw = tw.min(t.elapsed().as_secs_f64());
                }
                let t = Instant::now();
                for _ in 0..reps {
                    gemm(Isa::Avx2, Rows { data: &pf, lda: c, m: h * wp, taps: &taps }, &pw, Out::Padded { c: &mut y, ldc: n, wp, w, hp: h, h }, &ep, &mut s);
                }
                tf = tf.min(t.elapsed().as_secs_f64());
                let t = Instant::now();
                for _ in 0..reps {
                    let rows = QRows { data: &q, lda: c, m: h * wp, taps: &taps, scale: &sc, rows_per_scale: hp * wp };
                    super::gemm(Isa::Avx2, rows, pq.int16().unwrap(), 3, Out::Padded { c: &mut y, ldc: n, wp, w, hp: h, h }, &ep, &mut acc);
                }
                ti = ti.min(t.elapsed().as_secs_f64());
                let t = Instant::now();
                for _ in 0..reps {
                    pad_map(Isa::Avx2, &x, 1, h, w, c, 1, false, &mut q[..hp * wp * c], &mut sc);
                }
                tp = tp.min(t.elapsed().as_secs_f64());
            }
            println!("{h}x{w} c{c}→{n}: f32 {:.1}, int16 {:.1} GMAC/s ({:.2}×; min of 5 alternations, 1 thread); pad + quantize {:.1} % of the int16 product", macs / tf / 1e9, macs / ti / 1e9, tf / ti, 100.0 * tp / ti);
            if vnni {
                println!("  int16 AVX-512 VNNI {:.1} GMAC/s ({:.2}× the AVX2 int16 product)", macs / tv / 1e9, ti / tv);
            }
            if vnni && narrow {
                println!("  narrow panel: {:.1} GMAC/s with it, {:.1} without ({:.2}×)", macs / tv / 1e9, macs / tw / 1e9, tw / tv);
            }
        }
    }
}
