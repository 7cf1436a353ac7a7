//! The inference engine: DepthColNet's forward pass for the rollout loop,
//! without burn — prepacked weights, NHWC maps, convolutions as GEMMs with
//! fused bias / activation / residual epilogues, and buffers reused across
//! calls ([`Workspace`]).
//!
//! The burn model ([`DepthAnything`]) stays the reference (training, weight
//! import, parity with transformers); an engine is built from it
//! ([`DepthEngine::new`]) and computes the same function:
//! [`Precision::F32`] to ≈ 1e-5 relative, [`Precision::Bf16`] (bf16 operands,
//! f32 accumulation; AMX tiles where the CPU has them) to ≈ 1e-2, and
//! [`Precision::Int16`] (quantized 12-bit activations × 10-bit weights,
//! exact i32 sums, [`int16`]) to ≈ 1e-2 as well, and [`Precision::Int8`]
//! (8-bit activations and weights, [`int8`]) to ≈ 2e-2 (tested in `tests`
//! below, pixel-wise and on the navigation target).
//!
//! # Pipeline of [`DepthEngine::predict`]
//!
//! 1. `frames`: normalise (ImageNet) and bilinear-resize (half-pixel) the RGB8
//!    frames to the `S × S` input ([`input`]).
//! 2. `encoder`: patch embedding, blocks with adapters, tapped normed maps ([`encoder`]).
//! 3. `decoder`: CDEB, reassemble, fusion, head ([`decoder`]).
//! 4. `output`: bilinear-resize (half-pixel) the depth back to the frame size.
//!
//! Every frame's result is independent of the other frames in the batch
//! (see [`gemm`]), so a batch may be split across threads by the caller
//! (the engine itself runs on the calling thread) without changing a bit.

pub mod amx;
pub mod avx2;
pub mod avx2_int16;
pub mod avx512;
pub mod avx512_int16;
pub mod avx512_int8;
pub mod decoder;
pub mod encoder;
pub mod gemm;
pub mod input;
pub mod int16;
pub mod int8;
pub mod isa;
pub mod layers;
pub mod math;
pub mod ops;
pub mod simd;

use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::error::DepthError;
use super::model::DepthAnything;
use super::weights::export_tensors;
pub use isa::Isa;

/// Operand precision of the engine's matrix products.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Precision {
    /// f32 throughout (the reference's numbers to rounding).
    #[default]
    F32,
    /// bf16 operands, f32 accumulation (AMX-BF16 where available); all other
    /// operations (norms, softmax, resizes, epilogues) stay f32.
    Bf16,
    /// Symmetric integer operands — 10-bit weights per output column, 12-bit
    /// activations per row (dense layers) or per image (3 × 3 convolutions) —
    /// with exact i32 sums (`vpdpwssd` with AVX-512 VNNI, `vpmaddwd` on
    /// AVX2), dequantized in the f32
    /// epilogue; all other operations stay f32. See [`int16`].
    Int16,
    /// As [`Precision::Int16`] with 8-bit integers (`[−127, 127]`, the same
    /// scales per column, row and image), exact i32 sums on `vpdpbusd` with
    /// AVX-512 VNNI (twice `vpdpwssd`'s multiply-adds per instruction); other
    /// CPUs run a portable kernel with the same bits. See [`int8`].
    Int8,
}

/// How an engine is built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EngineOptions {
    /// Operand precision.
    pub precision: Precision,
    /// Kernels; `None` picks the fastest for `precision` ([`isa::best`]).
    pub isa: Option<Isa>,
    /// Side of the square map the DPT head runs at (`None`: the input side
    /// `S`, as Depth Anything). A smaller head (e.g. the fusion output, `2·4·S/p`)
    /// skips the bilinear upsampling before the last two convolutions.
    pub head_size: Option<usize>,
}

impl Default for EngineOptions {
    fn default() -> Self {
        Self { precision: Precision::F32, isa: None, head_size: None }
    }
}

/// Images the decoder processes at once ([`DepthEngine::predict`]).
const DECODER_CHUNK: usize = 1;

/// Time spent per stage by the calls that used a [`Workspace`], seconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StageTimes {
    /// Normalise + resize the frames.
    pub frames: f64,
    /// The ViT encoder.
    pub encoder: f64,
    /// CDEB + DPT decoder.
    pub decoder: f64,
    /// Resize the depth to the frame size.
    pub output: f64,
    /// Inside the encoder: patch embedding and tokens.
    pub enc_embed: f64,
    /// Inside the encoder: norm + qkv + attention + projection (+ adapter).
    pub enc_attention: f64,
    /// Inside the encoder: norm + MLP (+ adapter) and the tapped norms.
    pub enc_mlp: f64,
    /// Inside the decoder: CDEB.
    pub dec_cdeb: f64,
    /// Inside the decoder: projections, resize layers, `layer*_rn`.
    pub dec_reassemble: f64,
    /// Inside the decoder: the four fusion blocks.
    pub dec_fusion: f64,
    /// Inside the decoder: the output convolutions and the resize before them.
    pub dec_head: f64,
}

/// Buffers one thread reuses across [`DepthEngine::predict`] calls.
#[derive(Debug, Default)]
pub struct Workspace {
    norm: Vec<f32>,
    img: Vec<f32>,
    feats: [Vec<f32>; 4],
    head: Vec<f32>,
    enc: encoder::EncoderScratch,
    dec: decoder::DecoderScratch,
    /// Accumulated stage times.
    pub times: StageTimes,
}

/// DepthColNet's forward pass, packed for one input size and kernel family.
#[derive(Debug, Clone)]
pub struct DepthEngine {
    isa: Isa,
    precision: Precision,
    input: usize,
    grid: (usize, usize),
    head: usize,
    encoder: encoder::Encoder,
    decoder: decoder::Decoder,
}

impl DepthEngine {
    /// Packs `model` (its `cfg.input_size` input) with `opts`.
    pub fn new(model: &DepthAnything, opts: EngineOptions) -> Result<Self, DepthError> {
        let cfg = &model.cfg;
        let isa = opts.isa.unwrap_or_else(|| isa::best(opts.precision));
        if !isa.is_available() {
            return Err(DepthError::Input { message: format!("engine: the {} kernels do not run on this CPU", isa.name()) });
        }
        if isa == Isa::Amx && opts.precision != Precision::Bf16 {
            return Err(DepthError::Input { message: "engine: the AMX kernels compute in bf16 (precision = \"bf16\")".into() });
        }
        let s = cfg.input_size;
        let g = s / cfg.patch_size;
        let head = opts.head_size.unwrap_or(g * cfg.patch_size);
        if head == 0 {
            return Err(DepthError::Input { message: "engine: head_size must be ≥ 1".into() });
        }
        let t = export_tensors(model);
        let pos = model.pretrained.pos_embed_for(g, g).into_data().try_to_vec::<f32>().map_err(|e| DepthError::Input { message: format!("engine: position embeddings: {e:?}") })?;
        let pack = layers::Pack { isa, precision: opts.precision };
        Ok(Self {
            isa,
            precision: opts.precision,
            input: s,
            grid: (g, g),
            head,
            encoder: encoder::Encoder::load(&t, cfg, &pos, g * cfg.patch_size, pack)?,
            decoder: decoder::Decoder::load(&t, cfg, pack)?,
        })
    }

    /// The kernel family in use.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// The operand precision.
    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// Side of the head's output map.
    pub fn head_size(&self) -> usize {
        self.head
    }

    /// Relative depth of `w × h` RGB8 frames into `out` (`[n, h, w]`), as
    /// [`super::DepthModel::predict_batch`] computes it (see the module docs).
    ///
    /// # Panics
    /// If a frame is not `w·h·3` bytes or `out` is not `n·w·h` floats.
    pub fn predict(&self, rgb: &[&[u8]], w: usize, h: usize, out: &mut [f32], ws: &mut Workspace) {
        assert_eq!(out.len(), rgb.len() * w * h, "output buffer: expected n·w·h floats");
        let b = rgb.len();
        if b == 0 {
            return;
        }
        let t0 = Instant::now();
        input::frames_to_input(self.isa, rgb, w, h, self.input, &mut ws.norm, &mut ws.img);
        let t1 = Instant::now();
        self.encoder.forward(self.isa, &ws.img, b, &mut ws.feats, &mut ws.enc, &mut ws.times);
        let t2 = Instant::now();
        let (gh, gw) = self.grid;
        let hw_d = gh * gw * self.encoder.dim();
        let mut t3 = t2;
        let mut t_out = 0.0;
        // The decoder's maps grow to the head size: a few images at a time keep them in L2.
        for first in (0..b).step_by(DECODER_CHUNK) {
            let n = DECODER_CHUNK.min(b - first);
            let range = first * hw_d..(first + n) * hw_d;
            let [f0, f1, f2, f3] = &mut ws.feats;
            let feats = [&mut f0[range.clone()], &mut f1[range.clone()], &mut f2[range.clone()], &mut f3[range]];
            self.decoder.forward(self.isa, feats, n, gh, gw, (self.head, self.head), &mut ws.head, &mut ws.dec, &mut ws.times);
            let tm = Instant::now();
            input::resize_output(self.isa, &ws.head, n, self.head, w, h, &mut out[first * w * h..(first + n) * w * h]);
            t3 = Instant::now();
            t_out += (t3 - tm).as_secs_f64();
        }
        let times = &mut ws.times;
        times.frames += (t1 - t0).as_secs_f64();
        times.encoder += (t2 - t1).as_secs_f64();
        times.decoder += (t3 - t2).as_secs_f64() - t_out;
        times.output += t_out;
    }
}

#[cfg(test)]
mod tests;
