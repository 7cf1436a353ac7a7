//! DINOv2-style ViT encoder (`pretrained.*`): patch embedding, class token,
//! bicubically resized position embeddings, pre-norm blocks with LayerScale and
//! optional adapters, final norm on the intermediate outputs.

use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::module::attention;
use burn::tensor::ops::AttentionModuleOptions;
use burn::tensor::{Device, Tensor, activation};

use super::adapter::{Adapter, AdapterConfig};
use super::config::{DepthModelConfig, PosResize};
use super::resize::resize_pos_embed;

fn linear(i: usize, o: usize, device: &Device) -> Linear {
    LinearConfig::new(i, o).with_initializer(Initializer::Zeros).init(device)
}

fn layer_norm(d: usize, eps: f64, device: &Device) -> LayerNorm {
    LayerNormConfig::new(d).with_epsilon(eps).init(device)
}

/// `proj`: Conv2d(3 → D, kernel = stride = patch): `[B, 3, H, W] → [B, (H/p)(W/p), D]`.
#[derive(Module, Debug)]
pub struct PatchEmbed {
    /// Patch projection, weight `[D, 3, p, p]`.
    pub proj: Conv2d,
}

impl PatchEmbed {
    /// `x: [B, 3, H, W] → ([B, h·w, D], h, w)` with `h = H/p`, `w = W/p`.
    pub fn forward(&self, x: Tensor<4>) -> (Tensor<3>, usize, usize) {
        let y = self.proj.forward(x); // [B, D, h, w]
        let [b, d, h, w] = y.dims();
        (y.reshape([b, d, h * w]).swap_dims(1, 2), h, w)
    }
}

/// Multi-head self-attention with a fused `qkv` projection:
/// `softmax(Q Kᵀ/√d_h) V`, then `proj`.
#[derive(Module, Debug)]
pub struct Attention {
    /// `[D, 3D]` (burn layout); output columns are `[q | k | v]`, heads contiguous.
    pub qkv: Linear,
    /// `[D, D]`.
    pub proj: Linear,
    /// Number of heads.
    pub num_heads: usize,
}

impl Attention {
    /// `x: [B, N, D] → [B, N, D]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, n, d] = x.dims();
        let h = self.num_heads;
        let qkv = self.qkv.forward(x).reshape([b, n, 3, h, d / h]).permute([2, 0, 3, 1, 4]); // [3, B, H, N, dh]
        let q = qkv.clone().narrow(0, 0, 1).squeeze_dim::<4>(0);
        let k = qkv.clone().narrow(0, 1, 1).squeeze_dim::<4>(0);
        let v = qkv.narrow(0, 2, 1).squeeze_dim::<4>(0);
        let o = attention(q, k, v, None, None, AttentionModuleOptions::default()); // [B, H, N, dh]
        self.proj.forward(o.swap_dims(1, 2).reshape([b, n, d]))
    }
}

/// DINOv2 MLP: `fc2(GELU(fc1(x)))`.
#[derive(Module, Debug)]
pub struct Mlp {
    /// `[D, F]`.
    pub fc1: Linear,
    /// `[F, D]`.
    pub fc2: Linear,
}

impl Mlp {
    /// `x: [B, N, D] → [B, N, D]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.fc2.forward(activation::gelu(self.fc1.forward(x)))
    }
}

/// LayerScale: `x ↦ γ ⊙ x`, `gamma: [D]`.
#[derive(Module, Debug)]
pub struct LayerScale {
    /// Per-channel scale `[D]`.
    pub gamma: Param<Tensor<1>>,
}

impl LayerScale {
    /// `x: [B, N, D] → [B, N, D]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        x * self.gamma.val().unsqueeze::<3>()
    }
}

/// Pre-norm transformer block with the paper's adapters:
/// `a = Ad_attn(ls1(attn(norm1(x))))`, `x ← x + a`;
/// `f = Ad_ffn(ls2(mlp(norm2(x))))`, `x ← x + f`.
/// Each adapter acts on its sub-layer's output before the residual sum (Houlsby
/// placement); without adapters this is exactly DINOv2's block.
#[derive(Module, Debug)]
pub struct Block {
    /// Pre-attention LayerNorm.
    pub norm1: LayerNorm,
    /// Self-attention.
    pub attn: Attention,
    /// LayerScale after attention.
    pub ls1: LayerScale,
    /// Adapter after attention (trainable).
    pub adapter_attn: Option<Adapter>,
    /// Pre-FFN LayerNorm.
    pub norm2: LayerNorm,
    /// Feed-forward network.
    pub mlp: Mlp,
    /// LayerScale after the FFN.
    pub ls2: LayerScale,
    /// Adapter after the FFN (trainable).
    pub adapter_ffn: Option<Adapter>,
}

impl Block {
    /// `x: [B, N, D] → [B, N, D]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let mut a = self.ls1.forward(self.attn.forward(self.norm1.forward(x.clone())));
        if let Some(ad) = &self.adapter_attn {
            a = ad.forward(a);
        }
        let x = x + a;
        let mut f = self.ls2.forward(self.mlp.forward(self.norm2.forward(x.clone())));
        if let Some(ad) = &self.adapter_ffn {
            f = ad.forward(f);
        }
        x + f
    }
}

/// The encoder (`pretrained`).
#[derive(Module, Debug)]
pub struct DinoVit {
    /// Class token `[1, 1, D]`.
    pub cls_token: Param<Tensor<3>>,
    /// Position embeddings `[1, 1 + M², D]` of the pretrained `M×M` grid.
    pub pos_embed: Param<Tensor<3>>,
    /// Mask token `[1, D]` (carried for checkpoint fidelity; unused at inference).
    pub mask_token: Param<Tensor<2>>,
    /// Patch embedding.
    pub patch_embed: PatchEmbed,
    /// Transformer blocks.
    pub blocks: Vec<Block>,
    /// Final LayerNorm, applied to each intermediate output.
    pub norm: LayerNorm,
    /// Pretrained grid side `M`.
    pub pos_grid: usize,
    /// Position-embedding resize rule.
    #[module(skip)]
    pub pos_resize: PosResize,
}

/// Builds the encoder of `cfg` with zero parameters (see `depth::init` for values).
pub fn init_vit(cfg: &DepthModelConfig, device: &Device) -> DinoVit {
    let d = cfg.embed_dim;
    let zeros3 = |s: [usize; 3]| Param::from_tensor(Tensor::<3>::zeros(s, device));
    let adapter = || {
        (cfg.adapter_bottleneck > 0).then(|| AdapterConfig { dim: d, bottleneck: cfg.adapter_bottleneck }.init(device))
    };
    let blocks = (0..cfg.depth)
        .map(|_| Block {
            norm1: layer_norm(d, cfg.ln_eps, device),
            attn: Attention { qkv: linear(d, 3 * d, device), proj: linear(d, d, device), num_heads: cfg.num_heads },
            ls1: LayerScale { gamma: Param::from_tensor(Tensor::ones([d], device)) },
            adapter_attn: adapter(),
            norm2: layer_norm(d, cfg.ln_eps, device),
            mlp: Mlp { fc1: linear(d, cfg.ffn_dim, device), fc2: linear(cfg.ffn_dim, d, device) },
            ls2: LayerScale { gamma: Param::from_tensor(Tensor::ones([d], device)) },
            adapter_ffn: adapter(),
        })
        .collect();
    DinoVit {
        cls_token: zeros3([1, 1, d]),
        pos_embed: zeros3([1, 1 + cfg.pos_grid * cfg.pos_grid, d]),
        mask_token: Param::from_tensor(Tensor::zeros([1, d], device)),
        patch_embed: PatchEmbed {
            proj: Conv2dConfig::new([3, d], [cfg.patch_size, cfg.patch_size])
                .with_stride([cfg.patch_size, cfg.patch_size])
                .with_initializer(Initializer::Zeros)
                .init(device),
        },
        blocks,
        norm: layer_norm(d, cfg.ln_eps, device),
        pos_grid: cfg.pos_grid,
        pos_resize: cfg.pos_resize,
    }
}

impl DinoVit {
    /// Position embeddings for an `h×w` patch grid, `[1, 1 + h·w, D]`: the pretrained
    /// ones when the grid is the pretrained square, else the patch part resized by
    /// [`resize_pos_embed`] (the class position is kept).
    pub fn pos_embed_for(&self, h: usize, w: usize) -> Tensor<3> {
        let pe = self.pos_embed.val();
        let m = self.pos_grid;
        if h == w && h == m {
            return pe;
        }
        let [_, n, _] = pe.dims();
        let cls = pe.clone().narrow(1, 0, 1);
        let patch = pe.narrow(1, 1, n - 1);
        Tensor::cat(vec![cls, resize_pos_embed(patch, m, h, w, self.pos_resize)], 1)
    }

    /// Normed outputs of the blocks in `layers` (patch tokens only) as feature maps
    /// `[B, D, h, w]`, plus the patch grid `(h, w)`. `x: [B, 3, H, W]`, `H, W`
    /// multiples of the patch size.
    pub fn intermediate_layers(&self, x: Tensor<4>, layers: &[usize]) -> (Vec<Tensor<4>>, usize, usize) {
        let (tokens, h, w) = self.patch_embed.forward(x);
        let [b, _, d] = tokens.dims();
        let cls = self.cls_token.val().expand([b, 1, d]);
        let mut x = Tensor::cat(vec![cls, tokens], 1) + self.pos_embed_for(h, w);
        let last = *layers.iter().max().expect("at least one layer");
        let mut out = Vec::with_capacity(layers.len());
        for (i, blk) in self.blocks.iter().enumerate().take(last + 1) {
            x = blk.forward(x);
            if layers.contains(&i) {
                let y = self.norm.forward(x.clone()).narrow(1, 1, h * w); // [B, h·w, D]
                out.push(y.swap_dims(1, 2).reshape([b, d, h, w]));
            }
        }
        (out, h, w)
    }
}
