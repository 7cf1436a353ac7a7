//! The engine's two weight-carrying layers, built from PyTorch-layout
//! tensors (official Depth Anything keys, see [`crate::depth::weights::export_tensors`]):
//! [`Dense`] (`y = x·Wᵀ + b` on rows) and [`Conv`] (2-D convolution over
//! NHWC maps as im2col + [`gemm`]), plus the stride = kernel transposed
//! convolution [`UpConv`] of the DPT's resize layers.

use super::Precision;
use super::gemm::{Act, Epilogue, GemmScratch, Out, PackedWeights, Rows, gemm, gemm_bf16};
use super::int8;
use super::int16::{self, QRows};
use super::isa::Isa;
use super::ops::{self, ConvGeom, gather_conv_rows};
use crate::depth::error::DepthError;
use crate::depth::weights::Tensors;

/// Looks up `key` with the expected shape.
pub(super) fn tensor<'a>(t: &'a Tensors, key: &str, shape: &[usize]) -> Result<&'a [f32], DepthError> {
    match t.get(key) {
        Some((s, v)) if s == shape => Ok(v),
        Some((s, _)) => Err(DepthError::Input { message: format!("engine: tensor {key} has shape {s:?}, expected {shape:?}") }),
        None => Err(DepthError::Input { message: format!("engine: tensor {key} is missing") }),
    }
}

/// How layers are packed: the kernels and the operand precision.
#[derive(Debug, Clone, Copy)]
pub struct Pack {
    /// Kernel family.
    pub isa: Isa,
    /// Operand precision.
    pub precision: Precision,
}

/// `y = ε(x·Wᵀ + b)`, `W [out, in]` (PyTorch `nn.Linear`).
#[derive(Debug, Clone)]
pub struct Dense {
    /// Packed `Wᵀ [in, out]`.
    pub w: PackedWeights,
    /// Bias `[out]`.
    pub b: Vec<f32>,
}

impl Dense {
    /// `{prefix}.weight [out, in]` and `{prefix}.bias [out]`.
    pub fn load(t: &Tensors, prefix: &str, out: usize, inp: usize, p: Pack) -> Result<Self, DepthError> {
        let w = tensor(t, &format!("{prefix}.weight"), &[out, inp])?;
        let b = tensor(t, &format!("{prefix}.bias"), &[out])?.to_vec();
        Self::from_parts(w, b, out, inp, p).map_err(|e| DepthError::Input { message: format!("engine: {prefix}: {e}") })
    }

    /// From raw `[out, in]` weights (e.g. a conv flattened to `[out, in·k·k]`).
    ///
    /// # Errors
    /// A reduction the precision cannot sum exactly ([`PackedWeights::from_out_in`]).
    pub fn from_parts(w: &[f32], b: Vec<f32>, out: usize, inp: usize, p: Pack) -> Result<Self, DepthError> {
        Ok(Self { w: PackedWeights::from_out_in(w, out, 1, inp, p.isa, p.precision)?, b })
    }

    /// Output width.
    pub fn out(&self) -> usize {
        self.w.n
    }

    /// `m` rows of `x` (stride `lda`) into `y` (stride `ldy`): `v = act(x·Wᵀ + b)·scale`,
    /// stored or (`accumulate`) added.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        isa: Isa,
        m: usize,
        x: &[f32],
        lda: usize,
        y: &mut [f32],
        ldy: usize,
        act: Act,
        scale: Option<&[f32]>,
        accumulate: bool,
        s: &mut GemmScratch,
    ) {
        let ep = Epilogue { bias: Some(&self.b), act, scale, accumulate };
        gemm(isa, Rows { data: x, lda, m, taps: &[0] }, &self.w, Out::Dense { c: y, ldc: ldy }, &ep, s);
    }
}

/// Buffers of [`Conv::forward`].
#[derive(Debug, Default)]
pub struct ConvScratch {
    /// The zero-padded input map (f32 kernels) or im2col rows.
    padded: Vec<f32>,
    /// The zero-padded input map in bf16 (AMX).
    padded_bf16: Vec<u16>,
    /// The zero-padded input map quantized per image ([`Precision::Int16`]).
    padded_i16: Vec<i16>,
    /// The zero-padded input map as offset bytes, quantized per image ([`Precision::Int8`]).
    padded_u8: Vec<u8>,
    /// The per-image scales of `padded_i16` or `padded_u8`.
    scales: Vec<f32>,
    /// The product's buffers.
    pub gemm: GemmScratch,
}

/// The products of an integer implicit-GEMM convolution over `b` padded
/// `hp × wp` images of `h` rows: `(first image, rows, output grid height)`
/// — the whole stack at once, or image by image (every image quantized with
/// its own scale either way, see [`Conv::implicit`]).
fn quantized_calls(stacked: bool, b: usize, h: usize, hp: usize, wp: usize) -> Vec<(usize, usize, usize)> {
    if stacked { vec![(0, b * hp * wp, hp)] } else { (0..b).map(|img| (img, h * wp, h)).collect() }
}

/// Floats of one im2col chunk (≈ 256 KiB: stays in L2 with its product).
const CHUNK_FLOATS: usize = 64 * 1024;

/// Maps with fewer pixels than this are convolved as one stack of padded
/// images (fewer, taller products); larger ones image by image (no padding rows).
const STACK_BELOW: usize = 256;

/// A square 2-D convolution `[out, in, k, k]` (PyTorch `nn.Conv2d`) over NHWC
/// maps; weights reordered to `(ky, kx, in)` rows.
///
/// Stride 1 runs as an implicit GEMM over the zero-padded map (one weight
/// segment per tap, see [`super::gemm`]); other strides gather im2col rows.
#[derive(Debug, Clone)]
pub struct Conv {
    /// Packed `[k·k·in, out]`.
    pub w: PackedWeights,
    /// Bias `[out]` (zeros for bias-free convs).
    pub b: Vec<f32>,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Kernel side.
    pub k: usize,
    /// Stride.
    pub stride: usize,
    /// Padding.
    pub pad: usize,
    /// Kernels the weights were packed for.
    isa: Isa,
}

impl Conv {
    /// `{prefix}.weight [out, in, k, k]` and, when `bias`, `{prefix}.bias [out]`.
    #[allow(clippy::too_many_arguments)]
    pub fn load(t: &Tensors, prefix: &str, cout: usize, cin: usize, k: usize, stride: usize, pad: usize, bias: bool, p: Pack) -> Result<Self, DepthError> {
        let w = tensor(t, &format!("{prefix}.weight"), &[cout, cin, k, k])?;
        let b = if bias { tensor(t, &format!("{prefix}.bias"), &[cout])?.to_vec() } else { vec![0.0; cout] };
        // [out][in][ky][kx] → [out][(ky·k + kx)·in + in]
        let kk = k * k;
        let mut r = vec![0.0; cout * cin * kk];
        for o in 0..cout {
            for i in 0..cin {
                for t in 0..kk {
                    r[o * cin * kk + t * cin + i] = w[(o * cin + i) * kk + t];
                }
            }
        }
        // Stride 1: one segment per kernel row — the `k` taps of a row are
        // `k` consecutive pixels of the padded map, `k·in` contiguous values.
        let (segments, seg_len) = if stride == 1 && k > 1 { (k, k * cin) } else { (1, kk * cin) };
        let w = PackedWeights::from_out_in(&r, cout, segments, seg_len, p.isa, p.precision).map_err(|e| DepthError::Input { message: format!("engine: {prefix}: {e}") })?;
        Ok(Self { w, b, cin, cout, k, stride, pad, isa: p.isa })
    }

    /// Output size of an `h × w` input.
    pub fn out_size(&self, h: usize, w: usize) -> (usize, usize) {
        let g = self.geom(h, w);
        (g.out_h(), g.out_w())
    }

    fn geom(&self, h: usize, w: usize) -> ConvGeom {
        ConvGeom { h, w, c: self.cin, k: self.k, stride: self.stride, pad: self.pad }
    }

    /// `x [b, h, w, in]` → `y [b, oh, ow, out]`: `v = act(conv(x') + bias)`
    /// with `x' = max(x, 0)` when `relu_input`; stored or (`accumulate`) added.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(&self, isa: Isa, x: &[f32], b: usize, h: usize, w: usize, relu_input: bool, act: Act, accumulate: bool, y: &mut [f32], s: &mut ConvScratch) {
        assert_eq!(isa, self.isa, "a conv runs with the kernels it was packed for");
        let ep = Epilogue { bias: Some(&self.b), act, scale: None, accumulate };
        let g = self.geom(h, w);
        if self.k == 1 && self.stride == 1 && self.pad == 0 && !relu_input {
            let rows = Rows { data: x, lda: self.cin, m: b * h * w, taps: &[0] };
            gemm(isa, rows, &self.w, Out::Dense { c: y, ldc: self.cout }, &ep, &mut s.gemm);
        } else if self.w.segments > 1 {
            self.implicit(isa, x, b, h, w, relu_input, &ep, y, s);
        } else {
            let total = b * g.out_h() * g.out_w();
            let row = g.row_len();
            let chunk = (CHUNK_FLOATS / row).max(1);
            ops::grow(&mut s.padded, chunk.min(total) * row);
            let mut first = 0;
            while first < total {
                let n = chunk.min(total - first);
                gather_conv_rows(isa, x, g, first, n, relu_input, &mut s.padded[..n * row]);
                let rows = Rows { data: &s.padded[..n * row], lda: row, m: n, taps: &[0] };
                gemm(isa, rows, &self.w, Out::Dense { c: &mut y[first * self.cout..], ldc: self.cout }, &ep, &mut s.gemm);
                first += n;
            }
        }
    }

    /// Stride-1 convolution as implicit GEMM over the zero-padded map:
    /// output row `i` of the padded-width grid (`wp = w + 2p`) reads kernel
    /// row `ky` as the `k·in` values from pixel `i + ky·wp` of the padded map.
    /// (On AMX a segment is read rounded up to 32 values; the weights past
    /// `k·in` are zero, so the extra values, from the next pixel, add nothing.
    /// [`Precision::Int16`] reads it rounded up to even and [`Precision::Int8`]
    /// to a multiple of 4 the same way; both quantize the padded map per
    /// image, so stacked images keep their own scales: row `i` of the stack
    /// uses image `i / (hp·wp)`'s.)
    #[allow(clippy::too_many_arguments)]
    fn implicit(&self, isa: Isa, x: &[f32], b: usize, h: usize, w: usize, relu: bool, ep: &Epilogue, y: &mut [f32], s: &mut ConvScratch) {
        let (p, k) = (self.pad, self.k);
        let (hp, wp) = (h + 2 * p, w + 2 * p);
        assert!(k == 2 * p + 1, "same-size convolution");
        let stacked = h * w < STACK_BELOW;
        let amx = self.w.has_tiles();
        let c = self.cin;
        // Every row the kernels may read (up to the next multiple of 32, and a
        // segment rounded up to 32 values) past the last image.
        let tail = (32 + 2 * wp + 2 * p) * c + 32;
        let len = b * hp * wp * c + tail;
        let taps: Vec<usize> = (0..k).map(|ky| ky * wp * c).collect();
        if let Some(q) = self.w.int16() {
            let buf = ops::grow(&mut s.padded_i16, len);
            let scales = ops::grow(&mut s.scales, b);
            int16::pad_map(isa, x, b, h, w, c, p, relu, buf, scales);
            buf[b * hp * wp * c..].fill(0);
            for (first, m, grid_h) in quantized_calls(stacked, b, h, hp, wp) {
                let out = Out::Padded { c: &mut y[first * h * w * self.cout..], ldc: self.cout, wp, w, hp: grid_h, h };
                let rows = QRows { data: &s.padded_i16[first * hp * wp * c..len], lda: c, m, taps: &taps, scale: &s.scales[first..b], rows_per_scale: hp * wp };
                int16::gemm(isa, rows, q, self.w.segments, out, ep, s.gemm.acc());
            }
            return;
        }
        if let Some(q) = self.w.int8() {
            let buf = ops::grow(&mut s.padded_u8, len);
            let scales = ops::grow(&mut s.scales, b);
            int8::pad_map(isa, x, b, h, w, c, p, relu, buf, scales);
            buf[b * hp * wp * c..].fill(int8::ZERO);
            for (first, m, grid_h) in quantized_calls(stacked, b, h, hp, wp) {
                let out = Out::Padded { c: &mut y[first * h * w * self.cout..], ldc: self.cout, wp, w, hp: grid_h, h };
                let rows = QRows { data: &s.padded_u8[first * hp * wp * c..len], lda: c, m, taps: &taps, scale: &s.scales[first..b], rows_per_scale: hp * wp };
                int8::gemm(isa, rows, q, self.w.segments, out, ep, s.gemm.acc());
            }
            return;
        }
        if amx {
            let buf = ops::grow(&mut s.padded_bf16, len);
            ops::pad_map_bf16(isa, x, b, h, w, c, c, p, relu, buf);
            buf[b * hp * wp * c..].fill(0);
        } else {
            let buf = ops::grow(&mut s.padded, len);
            ops::pad_map(isa, x, b, h, w, self.cin, p, relu, self.w.bf16, buf);
            buf[b * hp * wp * c..].fill(0.0);
        }
        let calls: Vec<(usize, usize, usize)> = if stacked {
            vec![(0, b * hp * wp, 0)]
        } else {
            (0..b).map(|img| (img * hp * wp * c, h * wp, img * h * w * self.cout)).collect()
        };
        let grid_h = if stacked { hp } else { h };
        for (a_off, m, y_off) in calls {
            let out = Out::Padded { c: &mut y[y_off..], ldc: self.cout, wp, w, hp: grid_h, h };
            if amx {
                gemm_bf16(Rows { data: &s.padded_bf16[a_off..len], lda: c, m, taps: &taps }, &self.w, out, ep, &mut s.gemm);
            } else {
                gemm(isa, Rows { data: &s.padded[a_off..len], lda: c, m, taps: &taps }, &self.w, out, ep, &mut s.gemm);
            }
        }
    }
}

/// A transposed convolution with kernel = stride = `k` (`nn.ConvTranspose2d`,
/// weight `[in, out, k, k]`): each input pixel becomes a `k × k` output block,
/// `y[(y·k + dy, x·k + dx), o] = b[o] + Σ_i x[(y, x), i]·w[i, o, dy, dx]`.
#[derive(Debug, Clone)]
pub struct UpConv {
    /// `[in] → [(dy, dx, out)]` as one dense layer.
    dense: Dense,
    /// Output channels.
    pub cout: usize,
    /// Kernel = stride.
    pub k: usize,
}

impl UpConv {
    /// `{prefix}.weight [in, out, k, k]`, `{prefix}.bias [out]`.
    pub fn load(t: &Tensors, prefix: &str, cin: usize, cout: usize, k: usize, p: Pack) -> Result<Self, DepthError> {
        let w = tensor(t, &format!("{prefix}.weight"), &[cin, cout, k, k])?;
        let b = tensor(t, &format!("{prefix}.bias"), &[cout])?;
        let n = k * k * cout;
        // [out·k·k (dy, dx, o)][in]
        let mut r = vec![0.0; n * cin];
        for i in 0..cin {
            for o in 0..cout {
                for t in 0..k * k {
                    r[(t * cout + o) * cin + i] = w[(i * cout + o) * k * k + t];
                }
            }
        }
        let bias: Vec<f32> = (0..k * k).flat_map(|_| b.iter().copied()).collect();
        let dense = Dense::from_parts(&r, bias, n, cin, p).map_err(|e| DepthError::Input { message: format!("engine: {prefix}: {e}") })?;
        Ok(Self { dense, cout, k })
    }

    /// `x [b, h, w, in]` → `y [b, k·h, k·w, out]`; `tmp` is scratch.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(&self, isa: Isa, x: &[f32], b: usize, h: usize, w: usize, y: &mut [f32], tmp: &mut Vec<f32>, s: &mut GemmScratch) {
        let (k, c) = (self.k, self.cout);
        let n = self.dense.out();
        let cin = self.dense.w.k;
        let m = b * h * w;
        let tmp = ops::grow(tmp, m * n);
        self.dense.forward(isa, m, x, cin, tmp, n, Act::Identity, None, false, s);
        let (oh, ow) = (h * k, w * k);
        for p in 0..m {
            let (img, yy, xx) = (p / (h * w), (p / w) % h, p % w);
            for dy in 0..k {
                let dst = ((img * oh + yy * k + dy) * ow + xx * k) * c;
                y[dst..dst + k * c].copy_from_slice(&tmp[p * n + dy * k * c..p * n + (dy + 1) * k * c]);
            }
        }
    }
}
