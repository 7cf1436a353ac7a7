//! The ViT encoder (`pretrained.*`) on token rows `[b·T, D]`, `T = 1 + h·w`:
//! patch embedding + position embeddings, pre-norm blocks
//! `x ← x + Ad(ls₁·attn(LN₁ x))`, `x ← x + Ad(ls₂·mlp(LN₂ x))` with the
//! paper's adapters `Ad(a) = a + W_up·GELU(W_down·a)`, and the final norm of
//! the four tapped blocks' patch tokens, as NHWC maps `[b, h, w, D]`.

use super::gemm::{Act, GemmScratch};
use super::layers::{Dense, Pack, tensor};
use super::ops::{self, AttentionScratch};
use crate::depth::config::DepthModelConfig;
use crate::depth::error::DepthError;
use crate::depth::weights::Tensors;

/// LayerNorm parameters.
#[derive(Debug, Clone)]
pub(super) struct Norm {
    gamma: Vec<f32>,
    beta: Vec<f32>,
}

impl Norm {
    fn load(t: &Tensors, prefix: &str, d: usize) -> Result<Self, DepthError> {
        Ok(Self { gamma: tensor(t, &format!("{prefix}.weight"), &[d])?.to_vec(), beta: tensor(t, &format!("{prefix}.bias"), &[d])?.to_vec() })
    }
}

/// One adapter `a ↦ a + W_up·GELU(W_down·a)`.
#[derive(Debug, Clone)]
struct Adapter {
    down: Dense,
    up: Dense,
}

#[derive(Debug, Clone)]
struct Block {
    norm1: Norm,
    qkv: Dense,
    proj: Dense,
    ls1: Vec<f32>,
    adapter_attn: Option<Adapter>,
    norm2: Norm,
    fc1: Dense,
    fc2: Dense,
    ls2: Vec<f32>,
    adapter_ffn: Option<Adapter>,
}

/// The encoder's weights for one input size.
#[derive(Debug, Clone)]
pub struct Encoder {
    d: usize,
    heads: usize,
    patch: usize,
    /// Patch grid.
    pub grid: (usize, usize),
    eps: f32,
    patch_embed: Dense,
    /// Class token + its position embedding `[D]`.
    cls: Vec<f32>,
    /// Patch position embeddings `[h·w, D]` (resized to the grid).
    pos: Vec<f32>,
    blocks: Vec<Block>,
    norm: Norm,
    taps: [usize; 4],
}

/// Buffers of [`Encoder::forward`].
#[derive(Debug, Default)]
pub struct EncoderScratch {
    patches: Vec<f32>,
    x: Vec<f32>,
    n: Vec<f32>,
    qkv: Vec<f32>,
    o: Vec<f32>,
    a: Vec<f32>,
    h: Vec<f32>,
    attn: AttentionScratch,
    gemm: GemmScratch,
}

impl Encoder {
    /// Token width `D`.
    pub fn dim(&self) -> usize {
        self.d
    }

    /// The encoder of `cfg` for an `s × s` input; `pos_embed` is the
    /// position embedding `[1 + h·w, D]` already resized to the grid.
    pub fn load(t: &Tensors, cfg: &DepthModelConfig, pos_embed: &[f32], s: usize, p: Pack) -> Result<Self, DepthError> {
        let (d, pp) = (cfg.embed_dim, cfg.patch_size);
        let g = s / pp;
        let hw = g * g;
        assert_eq!(pos_embed.len(), (1 + hw) * d, "position embeddings for a {g}×{g} grid");
        let pw = tensor(t, "pretrained.patch_embed.proj.weight", &[d, 3, pp, pp])?;
        let pb = tensor(t, "pretrained.patch_embed.proj.bias", &[d])?.to_vec();
        let patch_embed = Dense::from_parts(pw, pb, d, 3 * pp * pp, p).map_err(|e| DepthError::Input { message: format!("engine: pretrained.patch_embed.proj: {e}") })?;
        let cls_tok = tensor(t, "pretrained.cls_token", &[1, 1, d])?;
        let cls: Vec<f32> = cls_tok.iter().zip(&pos_embed[..d]).map(|(a, b)| a + b).collect();
        let adapter = |pre: &str| -> Result<Option<Adapter>, DepthError> {
            if cfg.adapter_bottleneck == 0 {
                return Ok(None);
            }
            let k = cfg.adapter_bottleneck;
            Ok(Some(Adapter { down: Dense::load(t, &format!("{pre}.down"), k, d, p)?, up: Dense::load(t, &format!("{pre}.up"), d, k, p)? }))
        };
        let blocks = (0..cfg.depth)
            .map(|i| {
                let pre = format!("pretrained.blocks.{i}");
                Ok(Block {
                    norm1: Norm::load(t, &format!("{pre}.norm1"), d)?,
                    qkv: Dense::load(t, &format!("{pre}.attn.qkv"), 3 * d, d, p)?,
                    proj: Dense::load(t, &format!("{pre}.attn.proj"), d, d, p)?,
                    ls1: tensor(t, &format!("{pre}.ls1.gamma"), &[d])?.to_vec(),
                    adapter_attn: adapter(&format!("{pre}.adapter_attn"))?,
                    norm2: Norm::load(t, &format!("{pre}.norm2"), d)?,
                    fc1: Dense::load(t, &format!("{pre}.mlp.fc1"), cfg.ffn_dim, d, p)?,
                    fc2: Dense::load(t, &format!("{pre}.mlp.fc2"), d, cfg.ffn_dim, p)?,
                    ls2: tensor(t, &format!("{pre}.ls2.gamma"), &[d])?.to_vec(),
                    adapter_ffn: adapter(&format!("{pre}.adapter_ffn"))?,
                })
            })
            .collect::<Result<Vec<_>, DepthError>>()?;
        Ok(Self {
            d,
            heads: cfg.num_heads,
            patch: pp,
            grid: (g, g),
            eps: cfg.ln_eps as f32,
            patch_embed,
            cls,
            pos: pos_embed[d..].to_vec(),
            blocks,
            norm: Norm::load(t, "pretrained.norm", d)?,
            taps: cfg.intermediate_layers,
        })
    }

    /// `img [b, s, s, 3]` (normalised NHWC) → the four tapped feature maps
    /// `feats[j] [b, h, w, D]` (final-normed patch tokens).
    pub fn forward(&self, isa: super::Isa, img: &[f32], b: usize, feats: &mut [Vec<f32>; 4], s: &mut EncoderScratch, times: &mut super::StageTimes) {
        let mut clock = std::time::Instant::now();
        let mut lap = |acc: &mut f64| {
            let now = std::time::Instant::now();
            *acc += (now - clock).as_secs_f64();
            clock = now;
        };
        let (d, pp) = (self.d, self.patch);
        let (gh, gw) = self.grid;
        let (hw, t) = (gh * gw, 1 + gh * gw);
        let side = gw * pp;
        let kp = 3 * pp * pp;
        // 1. Patch rows in the conv weight's (c, ky, kx) order.
        s.patches.resize(b * hw * kp, 0.0);
        for img_i in 0..b {
            for py in 0..gh {
                for px in 0..gw {
                    let row = &mut s.patches[((img_i * gh + py) * gw + px) * kp..][..kp];
                    for c in 0..3 {
                        for ky in 0..pp {
                            let src = ((img_i * side + py * pp + ky) * side + px * pp) * 3 + c;
                            for kx in 0..pp {
                                row[(c * pp + ky) * pp + kx] = img[src + 3 * kx];
                            }
                        }
                    }
                }
            }
        }
        // 2. Tokens: [cls + pos₀ | patch·W + b + pos].
        s.x.resize(b * t * d, 0.0);
        s.n.resize(b * t * d, 0.0);
        self.patch_embed.forward(isa, b * hw, &s.patches, kp, &mut s.n, d, Act::Identity, None, false, &mut s.gemm);
        for img_i in 0..b {
            let x = &mut s.x[img_i * t * d..(img_i + 1) * t * d];
            x[..d].copy_from_slice(&self.cls);
            ops::add(isa, &s.n[img_i * hw * d..(img_i + 1) * hw * d], &self.pos, &mut x[d..]);
        }
        lap(&mut times.enc_embed);
        // 3. Blocks.
        let rows = b * t;
        s.qkv.resize(rows * 3 * d, 0.0);
        s.o.resize(rows * d, 0.0);
        s.a.resize(rows * d, 0.0);
        let last = self.taps.iter().copied().max().unwrap_or(0);
        for (i, blk) in self.blocks.iter().enumerate().take(last + 1) {
            ops::layer_norm(isa, &s.x, d, rows, d, &blk.norm1.gamma, &blk.norm1.beta, self.eps, &mut s.n, d);
            blk.qkv.forward(isa, rows, &s.n, d, &mut s.qkv, 3 * d, Act::Identity, None, false, &mut s.gemm);
            ops::attention(isa, &s.qkv, b, t, d, self.heads, &mut s.o, &mut s.attn);
            residual(isa, &blk.proj, &blk.ls1, blk.adapter_attn.as_ref(), rows, &s.o, d, &mut s.x, &mut s.a, &mut s.h, &mut s.gemm);
            lap(&mut times.enc_attention);
            ops::layer_norm(isa, &s.x, d, rows, d, &blk.norm2.gamma, &blk.norm2.beta, self.eps, &mut s.n, d);
            let f = blk.fc1.out();
            s.h.resize(rows * f.max(d), 0.0);
            blk.fc1.forward(isa, rows, &s.n, d, &mut s.h, f, Act::Gelu, None, false, &mut s.gemm);
            let hbuf = std::mem::take(&mut s.h);
            residual(isa, &blk.fc2, &blk.ls2, blk.adapter_ffn.as_ref(), rows, &hbuf, f, &mut s.x, &mut s.a, &mut s.o, &mut s.gemm);
            s.h = hbuf;
            for (j, &tap) in self.taps.iter().enumerate() {
                if tap == i {
                    feats[j].resize(b * hw * d, 0.0);
                    for img_i in 0..b {
                        let x = &s.x[(img_i * t + 1) * d..(img_i + 1) * t * d];
                        ops::layer_norm(isa, x, d, hw, d, &self.norm.gamma, &self.norm.beta, self.eps, &mut feats[j][img_i * hw * d..], d);
                    }
                }
            }
            lap(&mut times.enc_mlp);
        }
    }
}

/// `x += Ad(ls ⊙ (inp·Wᵀ + b))` (without an adapter: one fused product that
/// scales and accumulates); `a` and `h` are scratch.
#[allow(clippy::too_many_arguments)]
fn residual(
    isa: super::Isa,
    layer: &Dense,
    ls: &[f32],
    adapter: Option<&Adapter>,
    rows: usize,
    inp: &[f32],
    lda: usize,
    x: &mut [f32],
    a: &mut [f32],
    h: &mut Vec<f32>,
    s: &mut GemmScratch,
) {
    let d = layer.out();
    match adapter {
        None => layer.forward(isa, rows, inp, lda, x, d, Act::Identity, Some(ls), true, s),
        Some(ad) => {
            layer.forward(isa, rows, inp, lda, a, d, Act::Identity, Some(ls), false, s);
            let k = ad.down.out();
            h.resize(h.len().max(rows * k), 0.0);
            ad.down.forward(isa, rows, a, d, h, k, Act::Gelu, None, false, s);
            ad.up.forward(isa, rows, h, k, a, d, Act::Identity, None, true, s);
            ops::add_assign(isa, x, &a[..rows * d]);
        }
    }
}
