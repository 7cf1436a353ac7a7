//! Depth Anything V2 DPT decoder (`depth_head.*`): per-layer 1×1 projections,
//! resize layers (×4, ×2, identity, stride-2), 3×3 `layer{1..4}_rn`, four
//! feature-fusion blocks with residual conv units and bilinear upsampling, and
//! the output convs with ReLU.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::{Initializer, PaddingConfig2d};
use burn::tensor::{Device, Tensor, activation};

use super::config::DepthModelConfig;
use super::resize::bilinear_align_corners;

fn conv(i: usize, o: usize, k: usize, stride: usize, pad: usize, bias: bool, device: &Device) -> Conv2d {
    Conv2dConfig::new([i, o], [k, k])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
        .with_bias(bias)
        .with_initializer(Initializer::Zeros)
        .init(device)
}

fn deconv(i: usize, o: usize, k: usize, device: &Device) -> ConvTranspose2d {
    ConvTranspose2dConfig::new([i, o], [k, k]).with_stride([k, k]).with_initializer(Initializer::Zeros).init(device)
}

/// `x + conv2(ReLU(conv1(ReLU(x))))`, both 3×3 with bias (DPT `ResidualConvUnit`).
#[derive(Module, Debug)]
pub struct ResidualConvUnit {
    /// First 3×3 conv `[F, F, 3, 3]`.
    pub conv1: Conv2d,
    /// Second 3×3 conv `[F, F, 3, 3]`.
    pub conv2: Conv2d,
}

impl ResidualConvUnit {
    /// `x: [B, F, h, w] → [B, F, h, w]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = self.conv1.forward(activation::relu(x.clone()));
        x + self.conv2.forward(activation::relu(y))
    }
}

/// DPT feature fusion: `o = x₀ (+ rcu1(x₁))`, `o = rcu2(o)`, bilinear
/// (align corners) upsample to `size` (or ×2), then the 1×1 `out_conv`.
#[derive(Module, Debug)]
pub struct FeatureFusionBlock {
    /// 1×1 output conv with bias.
    pub out_conv: Conv2d,
    /// Residual unit on the skip input.
    pub res_conf_unit1: ResidualConvUnit,
    /// Residual unit on the sum.
    pub res_conf_unit2: ResidualConvUnit,
}

impl FeatureFusionBlock {
    /// `path: [B, F, h, w]`, `skip: [B, F, h, w]` (absent for the deepest block)
    /// → `[B, F, size]` (`size = (2h, 2w)` when `None`).
    pub fn forward(&self, path: Tensor<4>, skip: Option<Tensor<4>>, size: Option<[usize; 2]>) -> Tensor<4> {
        let mut o = path;
        if let Some(s) = skip {
            o = o + self.res_conf_unit1.forward(s);
        }
        o = self.res_conf_unit2.forward(o);
        let [_, _, h, w] = o.dims();
        let [th, tw] = size.unwrap_or([2 * h, 2 * w]);
        self.out_conv.forward(bilinear_align_corners(o, th, tw))
    }
}

/// The resize layers `resize_layers.{0, 1, 3}` (index 2 is the identity):
/// ×4 and ×2 transposed convs and a 3×3 stride-2 conv.
#[derive(Module, Debug)]
pub struct ResizeLayers {
    /// `resize_layers.0`: ConvTranspose2d(k = s = 4), weight `[c₀, c₀, 4, 4]`.
    pub up4: ConvTranspose2d,
    /// `resize_layers.1`: ConvTranspose2d(k = s = 2), weight `[c₁, c₁, 2, 2]`.
    pub up2: ConvTranspose2d,
    /// `resize_layers.3`: Conv2d(3×3, stride 2, pad 1), weight `[c₃, c₃, 3, 3]`.
    pub down2: Conv2d,
}

/// `depth_head.scratch`: the `*_rn` convs, the fusion blocks and the output convs.
#[derive(Module, Debug)]
pub struct Scratch {
    /// 3×3 no-bias `[F, c₀]`.
    pub layer1_rn: Conv2d,
    /// 3×3 no-bias `[F, c₁]`.
    pub layer2_rn: Conv2d,
    /// 3×3 no-bias `[F, c₂]`.
    pub layer3_rn: Conv2d,
    /// 3×3 no-bias `[F, c₃]`.
    pub layer4_rn: Conv2d,
    /// Shallowest fusion block.
    pub refinenet1: FeatureFusionBlock,
    /// Fusion block 2.
    pub refinenet2: FeatureFusionBlock,
    /// Fusion block 3.
    pub refinenet3: FeatureFusionBlock,
    /// Deepest fusion block (no skip input).
    pub refinenet4: FeatureFusionBlock,
    /// 3×3 `[F/2, F]`.
    pub output_conv1: Conv2d,
    /// `output_conv2.0`: 3×3 `[head_hidden, F/2]`.
    pub output_conv2_0: Conv2d,
    /// `output_conv2.2`: 1×1 `[1, head_hidden]`.
    pub output_conv2_2: Conv2d,
}

/// The DPT head (`depth_head`).
#[derive(Module, Debug)]
pub struct DptHead {
    /// Per-layer 1×1 projections `D → c_i` with bias.
    pub projects: Vec<Conv2d>,
    /// Resize layers.
    pub resize_layers: ResizeLayers,
    /// Refinement network.
    pub scratch: Scratch,
    /// Patch size (output is `14h × 14w` for patch 14).
    pub patch_size: usize,
}

/// Builds the head of `cfg` with zero parameters (see `depth::init` for values).
pub fn init_dpt(cfg: &DepthModelConfig, device: &Device) -> DptHead {
    let (d, f, c) = (cfg.embed_dim, cfg.features, cfg.out_channels);
    let fusion = || FeatureFusionBlock {
        out_conv: conv(f, f, 1, 1, 0, true, device),
        res_conf_unit1: ResidualConvUnit { conv1: conv(f, f, 3, 1, 1, true, device), conv2: conv(f, f, 3, 1, 1, true, device) },
        res_conf_unit2: ResidualConvUnit { conv1: conv(f, f, 3, 1, 1, true, device), conv2: conv(f, f, 3, 1, 1, true, device) },
    };
    DptHead {
        projects: c.iter().map(|&ci| conv(d, ci, 1, 1, 0, true, device)).collect(),
        resize_layers: ResizeLayers {
            up4: deconv(c[0], c[0], 4, device),
            up2: deconv(c[1], c[1], 2, device),
            down2: conv(c[3], c[3], 3, 2, 1, true, device),
        },
        scratch: Scratch {
            layer1_rn: conv(c[0], f, 3, 1, 1, false, device),
            layer2_rn: conv(c[1], f, 3, 1, 1, false, device),
            layer3_rn: conv(c[2], f, 3, 1, 1, false, device),
            layer4_rn: conv(c[3], f, 3, 1, 1, false, device),
            refinenet1: fusion(),
            refinenet2: fusion(),
            refinenet3: fusion(),
            refinenet4: fusion(),
            output_conv1: conv(f, f / 2, 3, 1, 1, true, device),
            output_conv2_0: conv(f / 2, cfg.head_hidden, 3, 1, 1, true, device),
            output_conv2_2: conv(cfg.head_hidden, 1, 1, 1, 0, true, device),
        },
        patch_size: cfg.patch_size,
    }
}

impl DptHead {
    /// Four feature maps `[B, D, h, w]` → relative depth `[B, p·h, p·w]` (≥ 0).
    pub fn forward(&self, feats: Vec<Tensor<4>>, h: usize, w: usize) -> Tensor<3> {
        let mut it = feats.into_iter().zip(&self.projects).map(|(x, p)| p.forward(x));
        let r = &self.resize_layers;
        let l1 = r.up4.forward(it.next().expect("4 features"));
        let l2 = r.up2.forward(it.next().expect("4 features"));
        let l3 = it.next().expect("4 features");
        let l4 = r.down2.forward(it.next().expect("4 features"));
        let s = &self.scratch;
        let (l1, l2, l3, l4) =
            (s.layer1_rn.forward(l1), s.layer2_rn.forward(l2), s.layer3_rn.forward(l3), s.layer4_rn.forward(l4));
        let size = |t: &Tensor<4>| {
            let [_, _, a, b] = t.dims();
            Some([a, b])
        };
        let p4 = s.refinenet4.forward(l4, None, size(&l3));
        let p3 = s.refinenet3.forward(p4, Some(l3), size(&l2));
        let p2 = s.refinenet2.forward(p3, Some(l2), size(&l1));
        let p1 = s.refinenet1.forward(p2, Some(l1), None);
        let o = s.output_conv1.forward(p1);
        let o = bilinear_align_corners(o, h * self.patch_size, w * self.patch_size);
        let o = activation::relu(s.output_conv2_0.forward(o));
        let o = activation::relu(s.output_conv2_2.forward(o));
        let [b, _, hh, ww] = o.dims();
        o.reshape([b, hh, ww])
    }
}
