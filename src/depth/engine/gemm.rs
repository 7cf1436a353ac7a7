//! Matrix products `C = ε(A·W)` of the engine: `A` activation rows,
//! `W [k, n]` weights packed once ([`PackedWeights`]), and a fused epilogue
//! `ε` ([`Epilogue`]: bias, activation, per-column scale, accumulation into `C`).
//!
//! `A`'s rows may be *segmented* ([`Rows::taps`]): the `k = taps·len` values
//! of row `i` are `len` consecutive values at each of the offsets
//! `i·lda + taps[t]`. A 3 × 3 convolution over a zero-padded NHWC map is then
//! a product without im2col (implicit GEMM): row `i` is output pixel `i` of
//! the padded-width grid, `lda = C`, and `taps` are the nine tap offsets
//! (`layers::Conv`). Rows whose output lies in the padding are computed and
//! dropped ([`Out::Padded`]).
//!
//! # Invariant: rows are independent of the batch
//!
//! Every kernel computes `C[i, j]` from row `i` of `A` and column `j` of `W`
//! alone, summing over `k` in one fixed order. A row's result therefore does
//! not depend on how many rows are in the call, where it sits in them, or how
//! a caller splits the rows between threads: a frame's depth map is the same
//! bit for bit at batch 1 and batch 32 (tested in `engine::tests`).
//!
//! # Kernels ([`Isa`])
//!
//! 1. `Portable`: `12 × 32` register blocks in plain Rust (`acc += a·b`, not fused).
//!    `Avx2`: the same blocks three rows at a time in ymm registers with FMA
//!    (the sums of the AVX-512 kernel), see [`super::avx2`].
//! 2. `Avx512`: the same blocks as 12 × 2 zmm accumulators with FMA, `A`
//!    broadcast straight from its rows, epilogue on the registers.
//! 3. `Amx`: 32 × 32 blocks of four 16 × 16 f32 tiles (`tdpbf16ps`, see
//!    [`super::amx`]); `A` in bf16, `W` as bf16 VNNI tiles.
//!
//! [`Precision::Bf16`] on a CPU without AMX rounds both operands to bf16 and
//! multiplies in f32, so the same model gives nearly (not bitwise) the same
//! numbers everywhere.
//!
//! [`Precision::Int16`] weights carry integer panels instead
//! ([`super::int16`]): dense rows are quantized per row in [`gemm`], the
//! implicit-GEMM convolutions quantize their padded map per image and call
//! [`super::int16::gemm`]. Integer sums are exact, so those results are
//! the same bits on every CPU (AVX-512 VNNI `vpdpwssd`, AVX2 `vpmaddwd` or
//! portable). [`Precision::Int8`] does the same with 8-bit panels
//! ([`super::int8`]: offset-byte activations, AVX-512 VNNI `vpdpbusd` or portable).

use super::Precision;
use super::amx;
use super::int8::{self, QWeights8};
use super::int16::{self, QWeights};
use super::isa::Isa;
use super::math;
use crate::depth::error::DepthError;

/// Rows per register block.
pub const MR: usize = 12;
/// Columns per packed panel (two 16-lane vectors).
pub const NR: usize = 32;

/// Weights `W [k, n]` in the layouts the kernels read; `k = segments·seg_len`
/// (one segment for a dense layer, one per kernel tap for a convolution).
#[derive(Debug, Clone)]
pub struct PackedWeights {
    /// Rows of `W` (the reduction length).
    pub k: usize,
    /// Columns of `W` (outputs).
    pub n: usize,
    /// Segments of `k` (taps).
    pub segments: usize,
    /// Length of a segment.
    pub seg_len: usize,
    /// Panels of up to [`NR`] columns, each `[k][width]` with `width` = 32, or
    /// 16 for a last panel of ≤ 16 columns; zero-padded past `n`.
    panels: Vec<f32>,
    /// AMX tiles (empty unless packed for [`Isa::Amx`]), segments padded to
    /// multiples of 32: see [`amx::pack_tiles`].
    tiles: Vec<u16>,
    /// The operands are bf16-rounded ([`Precision::Bf16`]).
    pub bf16: bool,
    /// The integer panels of [`Precision::Int16`] or [`Precision::Int8`]
    /// (`panels` is then empty); `None` for f32 and bf16.
    int: Option<IntPanels>,
}

/// The integer panels of one layer: one precision or the other, never both.
#[derive(Debug, Clone)]
enum IntPanels {
    /// Panels and column scales of [`Precision::Int16`].
    Int16(QWeights),
    /// 8-bit panels, column scales and offsets of [`Precision::Int8`].
    Int8(QWeights8),
}

impl PackedWeights {
    /// The int16 panels ([`Precision::Int16`] weights), else `None`.
    pub fn int16(&self) -> Option<&QWeights> {
        match &self.int {
            Some(IntPanels::Int16(q)) => Some(q),
            _ => None,
        }
    }

    /// The int8 panels ([`Precision::Int8`] weights), else `None`.
    pub fn int8(&self) -> Option<&QWeights8> {
        match &self.int {
            Some(IntPanels::Int8(q)) => Some(q),
            _ => None,
        }
    }

    /// Packs row-major `w [k, n]` (one segment) for `isa` at `precision`.
    ///
    /// # Panics
    /// If `w.len() != k·n` or `k·n == 0`.
    pub fn new(w: &[f32], k: usize, n: usize, isa: Isa, precision: Precision) -> Self {
        Self::segmented(w, 1, k, n, isa, precision)
    }

    /// Packs row-major `w [segments·seg_len, n]` whose rows come in
    /// `segments` runs of `seg_len` (a convolution's taps).
    ///
    /// Invariant: the f32 panels are laid out by [`panels`]`(n, k)`, the walk
    /// the kernels' [`for_each_block!`] reads them with; columns past `n` are zero.
    ///
    /// # Panics
    /// As [`Self::new`]; for [`Precision::Int16`] also if `k` exceeds
    /// [`int16::K_MAX`] ([`Self::from_out_in`] returns that as an error).
    pub fn segmented(w: &[f32], segments: usize, seg_len: usize, n: usize, isa: Isa, precision: Precision) -> Self {
        let k = segments * seg_len;
        assert_eq!(w.len(), k * n, "weights: expected {k}×{n} values");
        assert!(k > 0 && n > 0, "weights: empty {k}×{n}");
        if precision == Precision::Int16 {
            let q = QWeights::pack(w, segments, seg_len, n);
            return Self { k, n, segments, seg_len, panels: Vec::new(), tiles: Vec::new(), bf16: false, int: Some(IntPanels::Int16(q)) };
        }
        if precision == Precision::Int8 {
            let q = QWeights8::pack(w, segments, seg_len, n);
            return Self { k, n, segments, seg_len, panels: Vec::new(), tiles: Vec::new(), bf16: false, int: Some(IntPanels::Int8(q)) };
        }
        let bf16 = precision == Precision::Bf16;
        let round = |v: f32| if bf16 { math::bf16_round(v) } else { v };
        let mut packed = Vec::with_capacity(k * n.next_multiple_of(16));
        for p in panels(n, k) {
            for kk in 0..k {
                for j in 0..p.width {
                    packed.push(if j < p.cols { round(w[kk * n + p.j0 + j]) } else { 0.0 });
                }
            }
        }
        let tiles = if isa == Isa::Amx && bf16 { amx::pack_tiles(w, segments, seg_len, n) } else { Vec::new() };
        Self { k, n, segments, seg_len, panels: packed, tiles, bf16, int: None }
    }

    /// Packs PyTorch-layout weights `w [n, k]` (`out × in`, e.g. `nn.Linear`
    /// or a conv weight reordered to `[out, taps·in]`), transposing them.
    ///
    /// # Errors
    /// For [`Precision::Int16`], a reduction longer than [`int16::K_MAX`]
    /// (its i32 sums could overflow); for [`Precision::Int8`], longer than
    /// [`int8::K_MAX`].
    ///
    /// # Panics
    /// If `w.len() ≠ n·segments·seg_len` or that is 0.
    pub fn from_out_in(w: &[f32], n: usize, segments: usize, seg_len: usize, isa: Isa, precision: Precision) -> Result<Self, DepthError> {
        let k = segments * seg_len;
        assert_eq!(w.len(), k * n, "weights: expected {n}×{k} values");
        if precision == Precision::Int16 {
            int16::check_k(k).map_err(|message| DepthError::Input { message })?;
        }
        if precision == Precision::Int8 {
            int8::check_k(k).map_err(|message| DepthError::Input { message })?;
        }
        let mut t = vec![0.0; k * n];
        for o in 0..n {
            for i in 0..k {
                t[i * n + o] = w[o * k + i];
            }
        }
        Ok(Self::segmented(&t, segments, seg_len, n, isa, precision))
    }

    /// The AMX tiles (`[n/16][k₃₂/32][16][16][2]` bf16).
    pub(super) fn tiles(&self) -> &[u16] {
        &self.tiles
    }

    /// The f32 panel of `width` columns starting at offset `off`.
    pub(super) fn panel(&self, off: usize, width: usize) -> &[f32] {
        &self.panels[off..off + self.k * width]
    }

    /// Whether the AMX kernels can run these weights.
    pub fn has_tiles(&self) -> bool {
        !self.tiles.is_empty()
    }
}

/// Width of the panel starting `remaining` columns before the end.
pub(super) fn panel_width(remaining: usize) -> usize {
    if remaining > 16 { NR } else { 16 }
}

/// One column panel of packed weights (see [`panels`]).
///
/// Invariant: `cols ≤ width`, and `off` is where the packer put the panel
/// (packers and lookups iterate [`panels`]; [`for_each_block!`] writes the
/// same walk out).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Panel {
    /// First column.
    pub j0: usize,
    /// Width in the packed layout: [`NR`], or 16 for a last panel of ≤ 16 columns.
    pub width: usize,
    /// Columns of `W` in it, `min(width, n − j0)` (the rest is zero padding).
    pub cols: usize,
    /// Offset of the panel in the packed buffer: the widths of the panels
    /// before it times the values per column.
    pub off: usize,
}

/// The panels of an `n`-column weight matrix, left to right; `per_col`
/// values per column in the packed buffer (`k` for f32 panels, `2·pairs` for
/// int16 ones). The walk over the panels that packing and lookups share
/// (the kernels' [`for_each_block!`] writes the same walk out, for codegen).
///
/// Invariant: the panels tile `0..n` in order without gaps, each width is
/// [`panel_width`] of the columns left, and the offsets are the running sums
/// of `per_col·width`, so packer and kernels agree on where each panel lies.
#[inline(always)]
pub(super) fn panels(n: usize, per_col: usize) -> Panels {
    Panels { n, per_col, j0: 0, off: 0 }
}

/// Iterator of [`panels`]; keeps its invariant (gapless, in order, offsets
/// the running sums).
#[derive(Debug, Clone)]
pub(super) struct Panels {
    n: usize,
    per_col: usize,
    j0: usize,
    off: usize,
}

impl Iterator for Panels {
    type Item = Panel;

    /// The next panel (the invariant of [`panels`]).
    #[inline(always)]
    fn next(&mut self) -> Option<Panel> {
        if self.j0 >= self.n {
            return None;
        }
        let width = panel_width(self.n - self.j0);
        let p = Panel { j0: self.j0, width, cols: width.min(self.n - self.j0), off: self.off };
        self.off += self.per_col * width;
        self.j0 += width;
        Some(p)
    }
}

/// One register block of a blocked product: output rows `i0..i0 + rows`
/// (`rows ≤` [`MR`]) times one column panel.
///
/// Invariant: `1 ≤ rows ≤ MR` and `i0 + rows ≤ m` of the product
/// ([`for_each_block!`] makes them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Block {
    /// First row.
    pub i0: usize,
    /// Rows, `min(MR, m − i0)`.
    pub rows: usize,
    /// The columns.
    pub panel: Panel,
}

/// The loop the blocked kernels share (portable and AVX2, f32 and int16):
/// `for_each_block!(m, n, per_col, acc, out, ep, |blk| { kernel })` runs
/// `kernel` for every [`Block`] `blk` of an `m × n` product — blocks of
/// [`MR`] rows (outer) times the panels of [`panels`]`(n, per_col)` (inner,
/// the same walk written out) — where the kernel writes the block's f32
/// sums to `acc[r·NR + j]` (`r < rows`, `j < width`); then [`store_rows`]
/// applies the epilogue `ep` into `out` (a `&mut Out`).
///
/// Invariant: every `C[i, j]` of the product is stored once, from the block
/// holding row `i` and column `j`, and the kernel sees no other rows' values,
/// so (with kernels that sum a row in a fixed order) a row's result does not
/// depend on the batch (see the module docs).
///
/// Codegen: a macro, so the kernel is compiled in the caller's body exactly
/// as if the loops were written out there (with the caller's target
/// features, no call, no allocation). A closure or trait method through a
/// generic function did not keep it: the portable int16 kernel then lost its
/// SSE2 `pmaddwd` vectorisation (and ran ≈ 40 % slower), as did iterating
/// the panels with [`Panels`] in this loop.
macro_rules! for_each_block {
    ($m:expr, $n:expr, $per_col:expr, $acc:ident, $out:expr, $ep:expr, |$blk:ident| $kernel:block) => {{
        use $crate::depth::engine::gemm::{Block, MR, NR, Panel, panel_width, store_rows};
        let (m, n, per_col): (usize, usize, usize) = ($m, $n, $per_col);
        let out: &mut $crate::depth::engine::gemm::Out = $out;
        let mut i0 = 0;
        while i0 < m {
            let rows = MR.min(m - i0);
            // The block's output rows, once for all its panels.
            let mut offs = [$crate::depth::engine::gemm::DROPPED; MR];
            out.offsets(i0, &mut offs[..rows]);
            let (mut j0, mut off) = (0, 0);
            while j0 < n {
                let width = panel_width(n - j0);
                let cols = width.min(n - j0);
                let $blk = Block { i0, rows, panel: Panel { j0, width, cols, off } };
                $kernel
                store_rows(&offs[..rows], cols, $acc, NR, out, j0, $ep);
                off += per_col * width;
                j0 += width;
            }
            i0 += rows;
        }
    }};
}
pub(super) use for_each_block;

/// Activation of an epilogue.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Act {
    /// `v`.
    #[default]
    Identity,
    /// `max(v, 0)`.
    Relu,
    /// `v·Φ(v) = ½v(1 + erf(v/√2))` (exact GELU, as `torch.nn.GELU()`).
    Gelu,
}

/// What happens to an accumulated `s = Σ_k A[i,k]·W[k,j]` before it is stored:
/// `v = act(s + bias[j])·scale[j]`, then `C[i,j] = v` or `C[i,j] += v`.
#[derive(Debug, Clone, Copy, Default)]
pub struct Epilogue<'a> {
    /// Per-column bias `[n]`.
    pub bias: Option<&'a [f32]>,
    /// Activation after the bias.
    pub act: Act,
    /// Per-column scale `[n]` after the activation (LayerScale).
    pub scale: Option<&'a [f32]>,
    /// Add to `C` instead of overwriting it (residual connections).
    pub accumulate: bool,
}

impl<'a> Epilogue<'a> {
    /// `s + bias`.
    pub fn bias(bias: &'a [f32]) -> Self {
        Self { bias: Some(bias), ..Self::default() }
    }

    /// `act(s + bias)`.
    pub fn bias_act(bias: &'a [f32], act: Act) -> Self {
        Self { bias: Some(bias), act, ..Self::default() }
    }
}

/// The `A` operand: `m` rows of `data` at stride `lda`; segment `t` of row
/// `i` starts at `i·lda + taps[t]` (`taps = [0]` for a plain matrix).
#[derive(Debug, Clone, Copy)]
pub struct Rows<'a, T> {
    /// The values.
    pub data: &'a [T],
    /// Row stride.
    pub lda: usize,
    /// Rows.
    pub m: usize,
    /// Segment offsets (one per segment of the weights).
    pub taps: &'a [usize],
}

/// Where the rows of the product go.
#[derive(Debug)]
pub enum Out<'a> {
    /// Row `i` at `c[i·ldc..]`.
    Dense {
        /// Output buffer.
        c: &'a mut [f32],
        /// Row stride.
        ldc: usize,
    },
    /// Row `i` is pixel `(Y, x) = (i / wp, i % wp)` of a stack of padded
    /// grids `hp × wp`; with `(img, y) = (Y / hp, Y % hp)`, pixels with
    /// `x ≥ w` or `y ≥ h` are dropped, the others go to
    /// `c[((img·h + y)·w + x)·ldc..]`.
    Padded {
        /// Output buffer `[images, h, w, ldc]`.
        c: &'a mut [f32],
        /// Row stride (channels).
        ldc: usize,
        /// Padded width of the grid.
        wp: usize,
        /// True width.
        w: usize,
        /// Padded height of one image's grid.
        hp: usize,
        /// True height.
        h: usize,
    },
}

/// The offset [`Out::offsets`] gives a row whose output is dropped (it lies
/// in the padding of [`Out::Padded`]); no kept row's offset is this large
/// (it would leave no room for the row's values).
pub(super) const DROPPED: usize = usize::MAX;

impl Out<'_> {
    /// Offset of row `i` in the buffer, `None` for a dropped row.
    #[inline]
    pub(super) fn offset(&self, i: usize) -> Option<usize> {
        match *self {
            Out::Dense { ldc, .. } => Some(i * ldc),
            Out::Padded { ldc, wp, w, hp, h, .. } => {
                let (yy, x) = (i / wp, i % wp);
                let (img, y) = (yy / hp, yy % hp);
                (x < w && y < h).then(|| ((img * h + y) * w + x) * ldc)
            }
        }
    }

    /// Offsets of rows `i0..i0 + n` into `offs` ([`DROPPED`] for dropped
    /// rows, else [`Self::offset`]'s), stepping through the grid without a
    /// division per row. Plain integers, not `Option`s: LLVM wrote the
    /// 16-byte options of a dense block with two `vpscatterdq` per block
    /// (≈ 2 % of the int16 kernel's samples on a Zen 5).
    #[inline(always)]
    pub(super) fn offsets(&self, i0: usize, offs: &mut [usize]) {
        match *self {
            Out::Dense { ldc, .. } => {
                for (r, o) in offs.iter_mut().enumerate() {
                    *o = (i0 + r) * ldc;
                }
            }
            Out::Padded { ldc, wp, w, hp, h, .. } => {
                let (yy, mut x) = (i0 / wp, i0 % wp);
                let (mut img, mut y) = (yy / hp, yy % hp);
                for o in offs.iter_mut() {
                    *o = if x < w && y < h { ((img * h + y) * w + x) * ldc } else { DROPPED };
                    x += 1;
                    if x == wp {
                        x = 0;
                        y += 1;
                        if y == hp {
                            y = 0;
                            img += 1;
                        }
                    }
                }
            }
        }
    }

    /// The output buffer.
    pub(super) fn buf(&mut self) -> &mut [f32] {
        match self {
            Out::Dense { c, .. } | Out::Padded { c, .. } => c,
        }
    }
}

/// Buffers a [`gemm`] call reuses.
#[derive(Debug, Default)]
pub struct GemmScratch {
    /// `A` rounded to bf16 (f32 kernels at [`Precision::Bf16`]).
    rounded: Vec<f32>,
    /// Accumulators of one block (portable kernel, AMX tile output).
    acc: Vec<f32>,
    /// `A` in bf16, `[m padded to 32][k padded to 32]` (AMX, dense rows).
    a_bf16: Vec<u16>,
    /// `A` quantized, `[m][k rounded up to even]` ([`Precision::Int16`], dense rows).
    a_i16: Vec<i16>,
    /// The row scales of `a_i16` or `a_u8`.
    a_scale: Vec<f32>,
    /// `A` as offset bytes, `[m][k rounded up to 4]` ([`Precision::Int8`], dense rows).
    a_u8: Vec<u8>,
}

impl GemmScratch {
    /// The accumulator buffer the kernels reuse.
    pub(super) fn acc(&mut self) -> &mut Vec<f32> {
        &mut self.acc
    }
}

/// `C = ε(A·W)` with the kernels of `isa` (see the module docs);
/// [`Precision::Int16`] and [`Precision::Int8`] weights quantize `A` per row first.
///
/// # Panics
/// If a buffer is too short, the taps do not match the weights' segments,
/// `isa` does not run here, or the weights are integer and the rows
/// segmented (those come quantized per image: [`int16::gemm`], [`int8::gemm`]).
pub fn gemm(isa: Isa, a: Rows<f32>, w: &PackedWeights, mut out: Out, ep: &Epilogue, s: &mut GemmScratch) {
    check(&a, w, &mut out, ep);
    if a.m == 0 {
        return;
    }
    if let Some(q) = w.int16() {
        let rows = int16::quantize_rows(isa, &a, w.k, &mut s.a_i16, &mut s.a_scale);
        int16::gemm(isa, rows, q, w.segments, out, ep, &mut s.acc);
        return;
    }
    if let Some(q) = w.int8() {
        let rows = int8::quantize_rows(isa, &a, w.k, &mut s.a_u8, &mut s.a_scale);
        int8::gemm(isa, rows, q, w.segments, out, ep, &mut s.acc);
        return;
    }
    match isa {
        Isa::Amx if w.has_tiles() => {
            assert!(isa.is_available(), "gemm: AMX is not available on this CPU");
            assert_eq!(a.taps, [0], "gemm: segmented rows on AMX come as bf16 (gemm_bf16)");
            let kp = w.k.next_multiple_of(32);
            let mp = a.m.next_multiple_of(32);
            let buf = super::ops::grow(&mut s.a_bf16, mp * kp);
            amx::convert_rows(a.m, a.data, a.lda, w.k, kp, buf);
            buf[a.m * kp..].fill(0);
            let taps = [0usize];
            let rows = Rows { data: &s.a_bf16[..mp * kp], lda: kp, m: a.m, taps: &taps };
            amx::gemm(rows, w, out, ep, &mut s.acc);
        }
        Isa::Portable => blocked_portable(round_if(a, w, &mut s.rounded), w, out, ep, &mut s.acc),
        Isa::Avx2 => {
            assert!(isa.is_available(), "gemm: AVX2 is not available on this CPU");
            let a = round_if(a, w, &mut s.rounded);
            // SAFETY: AVX2 + FMA run here (checked above); `check` validated the buffers.
            unsafe { super::avx2::blocked(a, w, out, ep, &mut s.acc) };
        }
        _ => {
            assert!(Isa::Avx512.is_available(), "gemm: AVX-512 is not available on this CPU");
            let a = round_if(a, w, &mut s.rounded);
            // SAFETY: AVX-512 runs here (checked above); `check` validated the buffers.
            unsafe { super::avx512::blocked(a, w, out, ep) };
        }
    }
}

/// `C = ε(A·W)` on AMX with `A` already in bf16. Each segment is read as
/// `seg_len` rounded up to a multiple of 32 values (the packed weights are
/// zero past `seg_len`, so those values must only be finite).
///
/// # Panics
/// As [`gemm`]; also if the weights have no tiles.
pub fn gemm_bf16(a: Rows<u16>, w: &PackedWeights, mut out: Out, ep: &Epilogue, s: &mut GemmScratch) {
    assert!(w.has_tiles() && Isa::Amx.is_available(), "gemm_bf16: needs AMX weights");
    assert_eq!(a.taps.len(), w.segments, "gemm: {} taps for {} weight segments", a.taps.len(), w.segments);
    let segp = w.seg_len.next_multiple_of(32);
    let last = a.taps.iter().max().copied().unwrap_or(0) + segp;
    assert!(a.m == 0 || a.data.len() >= (a.m.next_multiple_of(32) - 1) * a.lda + last, "gemm_bf16: A is too short for its padded rows");
    check_out(a.m, w.n, &mut out, ep);
    if a.m > 0 {
        amx::gemm(a, w, out, ep, &mut s.acc);
    }
}

fn check(a: &Rows<f32>, w: &PackedWeights, out: &mut Out, ep: &Epilogue) {
    assert_eq!(a.taps.len(), w.segments, "gemm: {} taps for {} weight segments", a.taps.len(), w.segments);
    if a.m > 0 {
        let last = a.taps.iter().max().copied().unwrap_or(0) + w.seg_len;
        assert!(a.data.len() >= (a.m - 1) * a.lda + last, "gemm: A is shorter than {} rows at stride {}", a.m, a.lda);
    }
    check_out(a.m, w.n, out, ep);
}

/// Checks that `C` holds `m` rows of `n` columns and the epilogue `n` values.
pub(super) fn check_out(m: usize, n: usize, out: &mut Out, ep: &Epilogue) {
    if let Some(b) = ep.bias {
        assert_eq!(b.len(), n, "gemm: bias length");
    }
    if let Some(sc) = ep.scale {
        assert_eq!(sc.len(), n, "gemm: scale length");
    }
    let need = (0..m).rev().find_map(|i| out.offset(i)).map_or(0, |o| o + n);
    let ldc = match *out {
        Out::Dense { ldc, .. } | Out::Padded { ldc, .. } => ldc,
    };
    assert!(ldc >= n && out.buf().len() >= need, "gemm: C is too short for {m} rows of {n}");
}

/// `A` itself, or rounded to bf16 into `buf` for [`Precision::Bf16`] weights.
fn round_if<'a>(a: Rows<'a, f32>, w: &PackedWeights, buf: &'a mut Vec<f32>) -> Rows<'a, f32> {
    if !w.bf16 {
        return a;
    }
    buf.clear();
    buf.extend(a.data.iter().map(|&v| math::bf16_round(v)));
    Rows { data: buf, ..a }
}

/// The portable register-blocked product ([`for_each_block!`]): per block,
/// `acc += a·b` (not fused) in the order of the taps, then `k` within each.
fn blocked_portable(a: Rows<f32>, w: &PackedWeights, mut out: Out, ep: &Epilogue, acc: &mut Vec<f32>) {
    super::ops::grow(acc, MR * NR);
    for_each_block!(a.m, w.n, w.k, acc, &mut out, ep, |blk| {
        let width = blk.panel.width;
        let panel = w.panel(blk.panel.off, width);
        let mut block = [[0.0f32; NR]; MR];
        let mut kk = 0;
        for &tap in a.taps {
            for e in 0..w.seg_len {
                let brow = &panel[kk * width..(kk + 1) * width];
                for (r, row) in block.iter_mut().enumerate().take(blk.rows) {
                    let av = a.data[(blk.i0 + r) * a.lda + tap + e];
                    for (x, &bv) in row[..width].iter_mut().zip(brow) {
                        *x += av * bv;
                    }
                }
                kk += 1;
            }
        }
        for (r, row) in block.iter().enumerate().take(blk.rows) {
            acc[r * NR..r * NR + width].copy_from_slice(&row[..width]);
        }
    });
}

/// Applies the epilogue to a `rows × cols` block of accumulators
/// (`acc[r·stride + j]`), row `r` going to output offset `offs[r]` ([`Out::offsets`];
/// `None`: a dropped row), columns `j0..j0 + cols`.
///
/// Each step of `v = act(s + bias)·scale` runs over a whole row before the
/// next, with the activation chosen once per row: the loops have no branch
/// per element, so they vectorise in the caller's target features (the AVX2
/// kernel inlines this), and every element still sees the same operations in
/// the same order as `act(s + bias[j])·scale[j]` computed one at a time.
///
/// A whole panel (`cols` = 32 or 16) and the 8-column layers of the DPT
/// head get a copy of the loops with the width a constant, so they compile
/// to whole vectors with no remainder loop. [`for_each_block!`] computes
/// `offs` once per row block (no division per row), for all its panels.
#[inline(always)]
pub(super) fn store_rows(offs: &[usize], cols: usize, acc: &[f32], stride: usize, out: &mut Out, j0: usize, ep: &Epilogue) {
    // The same function each time, inlined: in the first three arms `cols`
    // is a literal there, so its loops have constant trip counts.
    match cols {
        NR => store_row_block(offs, NR, acc, stride, out, j0, ep),
        16 => store_row_block(offs, 16, acc, stride, out, j0, ep),
        8 => store_row_block(offs, 8, acc, stride, out, j0, ep),
        _ => store_row_block(offs, cols, acc, stride, out, j0, ep),
    }
}

/// [`store_rows`] for the rows at `offs` ([`DROPPED`]: a dropped row), `cols ≤ NR`
/// columns wide.
#[inline(always)]
fn store_row_block(offs: &[usize], cols: usize, acc: &[f32], stride: usize, out: &mut Out, j0: usize, ep: &Epilogue) {
    let bias = ep.bias.map(|b| &b[j0..j0 + cols]);
    let scale = ep.scale.map(|s| &s[j0..j0 + cols]);
    let mut row = [0.0f32; NR];
    let x = &mut row[..cols];
    for (r, &o) in offs.iter().enumerate() {
        if o == DROPPED {
            continue;
        }
        x.copy_from_slice(&acc[r * stride..r * stride + cols]);
        if let Some(b) = bias {
            for (v, &b) in x.iter_mut().zip(b) {
                *v += b;
            }
        }
        match ep.act {
            Act::Identity => {}
            Act::Relu => x.iter_mut().for_each(|v| *v = v.max(0.0)),
            Act::Gelu => x.iter_mut().for_each(|v| *v = math::gelu(*v)),
        }
        if let Some(s) = scale {
            for (v, &s) in x.iter_mut().zip(s) {
                *v *= s;
            }
        }
        let dst = &mut out.buf()[o + j0..o + j0 + cols];
        if ep.accumulate {
            for (d, &v) in dst.iter_mut().zip(x.iter()) {
                *d += v;
            }
        } else {
            dst.copy_from_slice(x);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn act(v: f64, a: Act) -> f64 {
        match a {
            Act::Identity => v,
            Act::Relu => v.max(0.0),
            Act::Gelu => math::gelu(v as f32) as f64,
        }
    }

    /// `C` in f64 for rows with taps: row `i`'s segment `t` at `i·lda + taps[t]`.
    fn reference(a: &Rows<f32>, seg_len: usize, w: &[f32], n: usize, ep: &Epilogue, c0: &[f32], ldc: usize) -> Vec<f64> {
        let mut out: Vec<f64> = c0.iter().map(|&v| v as f64).collect();
        for i in 0..a.m {
            for j in 0..n {
                let mut s = 0.0f64;
                for (t, &tap) in a.taps.iter().enumerate() {
                    for e in 0..seg_len {
                        s += a.data[i * a.lda + tap + e] as f64 * w[(t * seg_len + e) * n + j] as f64;
                    }
                }
                let v = act(s + ep.bias.map_or(0.0, |b| b[j] as f64), ep.act) * ep.scale.map_or(1.0, |s| s[j] as f64);
                let o = &mut out[i * ldc + j];
                *o = if ep.accumulate { *o + v } else { v };
            }
        }
        out
    }

    fn values(n: usize, seed: u32) -> Vec<f32> {
        (0..n).map(|i| (((i as u32).wrapping_mul(2654435761).wrapping_add(seed.wrapping_mul(40503)) >> 8) % 2001) as f32 / 1000.0 - 1.0).collect()
    }

    /// The float kernels (the int16 product has its own bounds, `int16::tests`).
    fn isas() -> Vec<(Isa, Precision)> {
        [(Isa::Portable, Precision::F32), (Isa::Portable, Precision::Bf16), (Isa::Avx2, Precision::F32), (Isa::Avx2, Precision::Bf16), (Isa::Avx512, Precision::F32), (Isa::Avx512, Precision::Bf16), (Isa::Amx, Precision::Bf16)]
            .into_iter()
            .filter(|(i, _)| i.is_available())
            .collect()
    }

    /// Every kernel and precision, [`Precision::Int16`] and [`Precision::Int8`] included.
    fn all_isas() -> Vec<(Isa, Precision)> {
        let int = [(Isa::Portable, Precision::Int16), (Isa::Avx2, Precision::Int16), (Isa::Avx512, Precision::Int16), (Isa::Portable, Precision::Int8), (Isa::Avx512, Precision::Int8)];
        isas().into_iter().chain(int.into_iter().filter(|(i, _)| i.is_available())).collect()
    }

    fn tolerance(p: Precision, k: usize) -> f64 {
        // bf16 operands: relative error ≤ 2⁻⁸ per operand.
        if p == Precision::Bf16 { 1.5e-2 * (k as f64).sqrt() } else { 1e-5 * k as f64 }
    }

    #[test]
    fn every_kernel_matches_a_double_precision_product_with_its_epilogue() {
        for (isa, precision) in isas() {
            for &(m, k, n) in &[(1, 1, 1), (5, 3, 17), (13, 40, 33), (26, 128, 384), (37, 70, 16), (64, 33, 65)] {
                let a = values(m * k, 1);
                let w = values(k * n, 2);
                let bias = values(n, 3);
                let scale = values(n, 4);
                let c0 = values(m * n, 5);
                let packed = PackedWeights::new(&w, k, n, isa, precision);
                for ep in [
                    Epilogue::default(),
                    Epilogue::bias_act(&bias, Act::Relu),
                    Epilogue { bias: Some(&bias), act: Act::Gelu, scale: Some(&scale), accumulate: true },
                ] {
                    let mut c = c0.clone();
                    let rows = Rows { data: &a, lda: k, m, taps: &[0] };
                    gemm(isa, rows, &packed, Out::Dense { c: &mut c, ldc: n }, &ep, &mut GemmScratch::default());
                    let want = reference(&rows, k, &w, n, &ep, &c0, n);
                    for (i, (&got, &want)) in c.iter().zip(&want).enumerate() {
                        assert!((got as f64 - want).abs() <= tolerance(precision, k), "{isa:?}/{precision:?} {m}x{k}x{n} {ep:?} [{i}]: {got} vs {want}");
                    }
                }
            }
        }
    }

    #[test]
    fn segmented_rows_and_padded_width_output() {
        // A 3 × 3 conv over a 1-channel... here 40-channel 6 × 5 map padded to 8 × 7,
        // as implicit GEMM: rows = padded-width pixels, taps = the nine offsets.
        let (h, wd, c, n) = (6usize, 5usize, 40usize, 20usize);
        let wp = wd + 2;
        let padded = {
            let mut p = vec![0.0f32; (h + 3) * wp * c];
            let v = values(h * wd * c, 9);
            for y in 0..h {
                for x in 0..wd {
                    p[((y + 1) * wp + x + 1) * c..][..c].copy_from_slice(&v[(y * wd + x) * c..][..c]);
                }
            }
            p
        };
        // One segment per kernel row: three consecutive pixels, 3·c values.
        let taps: Vec<usize> = (0..3).map(|ky| ky * wp * c).collect();
        let w = values(9 * c * n, 10);
        let bias = values(n, 11);
        let ep = Epilogue::bias_act(&bias, Act::Relu);
        let m = h * wp;
        let rows = Rows { data: &padded, lda: c, m, taps: &taps };
        let dense = reference(&rows, 3 * c, &w, n, &ep, &vec![0.0; m * n], n);
        for (isa, precision) in isas() {
            let packed = PackedWeights::segmented(&w, 3, 3 * c, n, isa, precision);
            let mut out = vec![f32::NAN; h * wd * n];
            let target = Out::Padded { c: &mut out, ldc: n, wp, w: wd, hp: h, h };
            if isa == Isa::Amx {
                // Segments read rounded up to 32 values: the extra ones meet zero weights.
                let bf: Vec<u16> = padded.iter().map(|&v| math::to_bf16_bits(v)).chain(std::iter::repeat_n(0, 64 * c)).collect();
                gemm_bf16(Rows { data: &bf, lda: c, m, taps: &taps }, &packed, target, &ep, &mut GemmScratch::default());
            } else {
                gemm(isa, rows, &packed, target, &ep, &mut GemmScratch::default());
            }
            for y in 0..h {
                for x in 0..wd {
                    for j in 0..n {
                        let (got, want) = (out[(y * wd + x) * n + j] as f64, dense[(y * wp + x) * n + j]);
                        assert!((got - want).abs() <= tolerance(precision, 9 * c), "{isa:?}/{precision:?} ({y},{x},{j}): {got} vs {want}");
                    }
                }
            }
        }
    }

    #[test]
    fn a_row_does_not_depend_on_the_rows_around_it() {
        for (isa, precision) in all_isas() {
            let (k, n) = (96, 48);
            let w = values(k * n, 7);
            let bias = values(n, 8);
            let packed = PackedWeights::new(&w, k, n, isa, precision);
            let ep = Epilogue::bias_act(&bias, Act::Gelu);
            let a = values(50 * k, 9);
            let mut all = vec![0.0; 50 * n];
            let run = |m: usize, a: &[f32], c: &mut [f32]| {
                gemm(isa, Rows { data: a, lda: k, m, taps: &[0] }, &packed, Out::Dense { c, ldc: n }, &ep, &mut GemmScratch::default())
            };
            run(50, &a, &mut all);
            for (start, len) in [(0, 1), (7, 1), (13, 20), (49, 1), (3, 47)] {
                let mut part = vec![0.0; len * n];
                run(len, &a[start * k..], &mut part);
                assert_eq!(part, all[start * n..(start + len) * n], "{isa:?}/{precision:?}: rows {start}..{}", start + len);
            }
        }
    }

    #[test]
    fn strides_and_out_in_layout() {
        let (m, k, n) = (4, 5, 3);
        let a = values(m * 8, 1); // lda = 8
        let w_out_in = values(n * k, 2);
        for (isa, _) in isas().into_iter().filter(|(_, p)| *p == Precision::F32) {
            let packed = PackedWeights::from_out_in(&w_out_in, n, 1, k, isa, Precision::F32).unwrap();
            let mut c = vec![f32::NAN; m * 6]; // ldc = 6
            gemm(isa, Rows { data: &a, lda: 8, m, taps: &[0] }, &packed, Out::Dense { c: &mut c, ldc: 6 }, &Epilogue::default(), &mut GemmScratch::default());
            for i in 0..m {
                for j in 0..n {
                    let want: f32 = (0..k).map(|kk| a[i * 8 + kk] * w_out_in[j * k + kk]).sum();
                    assert!((c[i * 6 + j] - want).abs() < 1e-5);
                }
                assert!(c[i * 6 + n..i * 6 + 6].iter().all(|v| v.is_nan()), "{isa:?}: columns past n are untouched");
            }
        }
    }
}
